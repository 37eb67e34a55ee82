"""swarm-gcs: the ground station. It sees only what the vehicles (MAVLink) and the swarm (Zenoh) say."""

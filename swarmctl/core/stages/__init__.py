"""The stages of one control step, in the order `decide()` runs them:

    hear      the exact Rcom check on what arrived; geometry to every neighbour heard
    perceive  Kalman-filter the readings; personal bests, the §4.3 history and its estimate
    divide    captures and gossip, task division (§2.6-2.7) and the mode machine
    steer     roaming (Eq. 2-6) or particle swarm search (Eq. 7-13) by mode
    avoid     collision avoidance, the Vmax clamp (§2.5) and the geofence

Each takes typed inputs and returns a typed result; none keeps state between calls.
"""

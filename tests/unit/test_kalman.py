import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from swarmctl.core.kalman import KalmanParams, kalman_step

PRM = KalmanParams(dt_s=1.0, process_var_abs=1e-8, process_var_rel=2e-3, measurement_var=0.005**2, init_rate_var=1e-2)


def _filterpy(z0: float) -> KalmanFilter:
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.F = np.array([[1.0, 1.0], [0.0, 1.0]])
    kf.H = np.array([[1.0, 0.0]])
    kf.R = np.array([[PRM.measurement_var]])
    kf.x = np.array([[z0], [0.0]])
    kf.P = np.diag([PRM.measurement_var, PRM.init_rate_var])
    return kf


def test_batched_filter_matches_filterpy_step_by_step():
    g = np.random.default_rng(3)
    truth = 1000.0 / np.linspace(140.0, 60.0, 80) ** 2  # a robot closing in on a source
    z = truth + g.normal(0, 0.005, truth.size)
    x, p, on = np.zeros((1, 2)), np.zeros((1, 3)), np.zeros(1, bool)
    x, p, on = kalman_step(x, p, on, z[:1], PRM)
    ref = _filterpy(z[0])
    for k in range(1, z.size):
        ref.Q = Q_discrete_white_noise(dim=2, dt=1.0, var=float(PRM.process_var(x[0, 0])))
        x, p, on = kalman_step(x, p, on, z[k : k + 1], PRM)
        ref.predict()
        ref.update(np.array([[z[k]]]))
        np.testing.assert_allclose(x[0], ref.x[:, 0], rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(p[0], [ref.P[0, 0], ref.P[0, 1], ref.P[1, 1]], rtol=1e-9, atol=1e-16)


def test_filtering_shrinks_the_noise_of_a_ramping_reading():
    # a searching robot near the edge of detection: 200 m -> 170 m in 60 steps, 200 repetitions
    g = np.random.default_rng(11)
    truth = 1000.0 / np.linspace(200.0, 170.0, 60) ** 2
    raw, filt = [], []
    for _ in range(200):
        z = truth + g.normal(0, 0.005, truth.size)
        x, p, on = np.zeros((1, 2)), np.zeros((1, 3)), np.zeros(1, bool)
        est = []
        for k in range(z.size):
            x, p, on = kalman_step(x, p, on, z[k : k + 1], PRM)
            est.append(x[0, 0])
        raw.append(z[20:] - truth[20:])
        filt.append(np.array(est)[20:] - truth[20:])
    raw_rmse = np.sqrt(np.mean(np.square(raw)))
    kf_rmse = np.sqrt(np.mean(np.square(filt)))
    assert kf_rmse < 0.75 * raw_rmse
    assert abs(np.mean(filt)) < 0.1 * raw_rmse  # and does not bias the level
    assert p[0, 0] < PRM.measurement_var  # the filter knows it is better than one reading


def test_a_lost_reading_resets_the_filter_and_a_new_one_initialises_it():
    x, p, on = np.zeros((2, 2)), np.zeros((2, 3)), np.zeros(2, bool)
    x, p, on = kalman_step(x, p, on, np.array([0.2, np.nan]), PRM)
    assert on.tolist() == [True, False] and x[0, 0] == 0.2
    x, p, on = kalman_step(x, p, on, np.array([np.nan, 0.3]), PRM)
    assert on.tolist() == [False, True] and x[1, 0] == 0.3 and x[0, 0] == 0.0


def test_a_silent_sensor_keeps_the_prediction_as_filterpy_predict_does():
    # a step with no sample at all (not an empty one): filters coast on x = F x, P = F P F' + Q
    z = 1000.0 / np.linspace(140.0, 120.0, 10) ** 2
    x, p, on = np.zeros((1, 2)), np.zeros((1, 3)), np.zeros(1, bool)
    ref = _filterpy(z[0])
    x, p, on = kalman_step(x, p, on, z[:1], PRM)
    for k in range(1, 6):
        ref.Q = Q_discrete_white_noise(dim=2, dt=1.0, var=float(PRM.process_var(x[0, 0])))
        x, p, on = kalman_step(x, p, on, z[k : k + 1], PRM)
        ref.predict()
        ref.update(np.array([[z[k]]]))
    for _ in range(3):  # silent: whatever `z` holds is not looked at
        ref.Q = Q_discrete_white_noise(dim=2, dt=1.0, var=float(PRM.process_var(x[0, 0])))
        var_before = p[0, 0]
        x, p, on = kalman_step(x, p, on, np.array([0.0]), PRM, hold=np.array([True]))
        ref.predict()
        assert on[0] and p[0, 0] > var_before
        np.testing.assert_allclose(x[0], ref.x[:, 0], rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(p[0], [ref.P[0, 0], ref.P[0, 1], ref.P[1, 1]], rtol=1e-9, atol=1e-16)
    # a filter that was off stays off while its sensor is silent
    x2, p2, on2 = kalman_step(np.zeros((1, 2)), np.zeros((1, 3)), np.zeros(1, bool), np.array([0.3]), PRM,
                              hold=np.array([True]))  # fmt: skip
    assert not on2[0]


def test_process_noise_is_filterpys_q_discrete_white_noise_bit_for_bit():
    """The robot does not import filterpy (it would pull in scipy): Q is written out, and must stay
    exactly filterpy's."""
    from swarmctl.core.kalman import process_noise

    for dt in (0.05, 0.1, 0.25, 1.0, 2.0):
        for var in (1.0, 1e-8, 2e-3):
            q = Q_discrete_white_noise(dim=2, dt=dt, var=var)
            assert process_noise(dt, var) == (q[0, 0], q[0, 1], q[1, 1])

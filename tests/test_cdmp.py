"""Cartesian DMP: reproduction, convergence, temporal scaling, batching, bad input."""

import numpy as np
import pytest

from throwing_env import quaternion as quat
from throwing_env.cdmp import CDMP, CDMPConfig, CDMPParams, full_vector_size
from throwing_env.layout import DEFAULT_LAYOUT, PlanarPose, PlanarThrowLayout, minimum_jerk_demo


def smooth_demo(duration=1.0, dt=0.002):
    """A smooth 3-D demonstration that starts and ends at rest, with 3-D orientation change."""
    t = np.arange(0.0, duration + dt / 2, dt)
    s = t / duration
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    bump = np.sin(np.pi * s) ** 2
    positions = np.stack([0.3 * blend + 0.05 * bump, 0.1 * bump, 0.2 * blend - 0.1 * bump**2], axis=-1)
    axis = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])
    quaternions = quat.multiply(
        quat.about_axis(np.deg2rad(90) * blend, axis), quat.about_axis(0.4 * bump, np.array([1.0, 0, 0]))
    )
    return t, positions, quaternions


def random_thetas(n, seed=0, layout=DEFAULT_LAYOUT):
    base = layout.fit(CDMP(), *minimum_jerk_demo(layout))
    rng = np.random.default_rng(seed)
    thetas = base + rng.normal(0.0, 20.0, (n, layout.size))
    thetas[:, layout.tau] = rng.uniform(0.5, 1.5, n)
    return thetas


def test_reproduces_smooth_demonstration():
    t, p, q = smooth_demo()
    dmp = CDMP()
    traj = dmp.integrate(dmp.fit(t, p, q), dt=0.002)
    assert traj.positions.shape == p.shape
    pos_rms = np.sqrt(np.mean(np.sum((traj.positions - p) ** 2, axis=-1)))
    ori_err = np.linalg.norm(quat.rotation_vector(traj.quaternions, q), axis=-1)
    ori_rms_deg = np.rad2deg(np.sqrt(np.mean(ori_err**2)))
    assert pos_rms < 1e-3, f"position RMS error {pos_rms * 1e3:.3f} mm"
    assert ori_rms_deg < 0.5, f"orientation RMS error {ori_rms_deg:.3f} deg"


def test_velocities_are_consistent_with_positions():
    t, p, q = smooth_demo()
    dmp = CDMP()
    traj = dmp.integrate(dmp.fit(t, p, q), dt=0.001)
    numeric = np.gradient(traj.positions, traj.times, axis=0)
    assert np.max(np.abs(numeric - traj.velocities)) < 1e-2 * np.max(np.abs(traj.velocities))
    numeric_acc = np.gradient(traj.velocities, traj.times, axis=0)
    assert np.max(np.abs(numeric_acc[5:-5] - traj.accelerations[5:-5])) < 2e-2 * np.max(
        np.abs(traj.accelerations)
    )


@pytest.mark.parametrize("which", ["demo", "random"])
def test_converges_to_goal_with_unit_quaternions(which):
    dmp = CDMP()
    if which == "demo":
        params = dmp.fit(*smooth_demo())
    else:
        params = DEFAULT_LAYOUT.to_full(random_thetas(1, seed=3)[0])
    traj = dmp.integrate(params, dt=0.002, duration=4.0 * float(params.tau))
    assert np.linalg.norm(traj.positions[-1] - params.goal_position) < 1e-4
    assert np.linalg.norm(quat.rotation_vector(params.goal_quaternion, traj.quaternions[-1])) < 1e-4
    assert np.max(np.abs(np.linalg.norm(traj.quaternions, axis=-1) - 1.0)) < 1e-12
    assert np.linalg.norm(traj.velocities[-1]) < 1e-3


def test_tau_scales_time_only():
    dmp = CDMP()
    params = dmp.fit(*smooth_demo())
    slow = CDMPParams(**{**params.__dict__, "tau": np.asarray(2.0 * params.tau)})
    fast = dmp.integrate(params, dt=0.002)
    # Same number of steps per tau: the same path, sample for sample, in twice the time.
    scaled = dmp.integrate(slow, dt=0.004)
    assert scaled.times[-1] == pytest.approx(2.0 * fast.times[-1])
    np.testing.assert_allclose(scaled.positions, fast.positions, atol=1e-12)
    np.testing.assert_allclose(scaled.quaternions, fast.quaternions, atol=1e-12)
    np.testing.assert_allclose(scaled.velocities, 0.5 * fast.velocities, atol=1e-10)
    # And at the same dt the slow one visits the fast one's path at every other sample.
    same_dt = dmp.integrate(slow, dt=0.002)
    assert np.max(np.abs(same_dt.positions[::2] - fast.positions)) < 2e-3


def test_batched_equals_one_at_a_time():
    dmp, layout = CDMP(), DEFAULT_LAYOUT
    thetas = random_thetas(40, seed=1)
    batched = dmp.integrate(layout.to_full(thetas))
    assert batched.positions.shape[0] == 40
    for i, theta in enumerate(thetas):
        one = dmp.integrate(layout.to_full(theta))
        k = one.n_samples
        assert batched.n_samples[i] == k
        for name in (
            "positions",
            "quaternions",
            "velocities",
            "accelerations",
            "angular_velocities",
            "angular_accelerations",
        ):
            np.testing.assert_allclose(
                getattr(batched, name)[i, :k], getattr(one, name), atol=1e-9, rtol=1e-9, err_msg=name
            )


def test_batch_with_shared_tau_equals_mixed_tau_batch():
    # Few distinct durations take the lfilter path, many the time loop: same numbers.
    dmp, layout = CDMP(), DEFAULT_LAYOUT
    thetas = random_thetas(20, seed=2)
    shared = thetas.copy()
    shared[:, layout.tau] = 0.8
    mixed = np.vstack([shared, thetas])  # 21 distinct durations
    a = dmp.integrate(layout.to_full(shared))
    b = dmp.integrate(layout.to_full(mixed))
    k = a.positions.shape[1]
    np.testing.assert_allclose(b.positions[:20, :k], a.positions, atol=1e-10)
    np.testing.assert_allclose(b.quaternions[:20, :k], a.quaternions, atol=1e-10)


def test_planar_fast_path_matches_general_quaternion_system():
    dmp, layout = CDMP(), DEFAULT_LAYOUT
    params = layout.to_full(random_thetas(3, seed=4))
    planar = dmp.integrate(params)
    # A tiny rot_x weight makes the orientation non-planar: the general loop runs.
    wo = params.orientation_weights.copy()
    wo[:, 0, 0] = 1e-9
    general = dmp.integrate(CDMPParams(**{**params.__dict__, "orientation_weights": wo}))
    np.testing.assert_allclose(general.quaternions, planar.quaternions, atol=1e-8)
    np.testing.assert_allclose(general.angular_velocities, planar.angular_velocities, atol=1e-6)
    np.testing.assert_allclose(general.positions, planar.positions, atol=1e-14)


def test_planar_layout_slices_and_round_trip():
    layout = DEFAULT_LAYOUT
    assert layout.size == 76 and layout.tau == 75
    assert (layout.w_x, layout.w_z, layout.w_rot_y) == (slice(0, 25), slice(25, 50), slice(50, 75))
    assert layout.names[0] == "w_x[0]" and layout.names[75] == "tau"
    theta = random_thetas(1, seed=5)[0]
    full = layout.to_full(theta)
    vector = full.to_vector()
    assert vector.shape == (165,) == (full_vector_size(25),)
    back = layout.from_full(CDMPParams.from_vector(vector))
    np.testing.assert_array_equal(back, theta)
    # Batched too.
    thetas = random_thetas(4, seed=6)
    np.testing.assert_array_equal(layout.from_full(layout.to_full(thetas)), thetas)


def test_planar_trajectory_stays_in_plane():
    layout = DEFAULT_LAYOUT
    traj = CDMP().integrate(layout.to_full(random_thetas(1, seed=7)[0]))
    assert np.allclose(traj.positions[:, 1], layout.plane_y, atol=1e-12)
    path = layout.planar_path(traj)
    assert path[0, 2] == pytest.approx(layout.start.rot_y)
    assert np.allclose(traj.angular_velocities[:, [0, 2]], 0.0, atol=1e-12)


def test_layout_fit_reproduces_demo():
    layout = DEFAULT_LAYOUT
    t, x, z, rot = minimum_jerk_demo(layout, duration=0.8)
    theta = layout.fit(CDMP(), t, x, z, rot)
    assert theta[layout.tau] == pytest.approx(0.8)
    path = layout.planar_path(CDMP().integrate(layout.to_full(theta)))
    assert np.max(np.abs(path[:, 0] - x)) < 1e-3 and np.max(np.abs(path[:, 1] - z)) < 1e-3
    assert np.max(np.abs(path[:, 2] - rot)) < np.deg2rad(0.5)


def test_from_full_refuses_parameters_of_another_layout():
    layout = DEFAULT_LAYOUT
    full = layout.to_full(random_thetas(1)[0])
    other = PlanarThrowLayout(start=PlanarPose(0.0, 0.7, 1.0), goal=layout.goal, plane_y=layout.plane_y)
    with pytest.raises(ValueError, match="start_position"):
        other.from_full(full)
    wp = full.position_weights.copy()
    wp[3, 1] = 0.5
    with pytest.raises(ValueError, match="w_y"):
        layout.from_full(CDMPParams(**{**full.__dict__, "position_weights": wp}))
    with pytest.raises(ValueError, match="N = 25"):
        PlanarThrowLayout(start=layout.start, goal=layout.goal, n_basis=10).from_full(full)


def test_width_rules_and_config_validation():
    gaussian = CDMP(CDMPConfig(width_rule="gaussian"))
    paper = CDMP(CDMPConfig(width_rule="paper"))
    np.testing.assert_allclose(gaussian.widths, 2.0 * paper.widths)
    assert gaussian.widths[-1] == gaussian.widths[-2]
    assert gaussian.centres[0] == 1.0 and gaussian.centres[-1] == pytest.approx(np.exp(-2.0))
    with pytest.raises(ValueError, match="width_rule"):
        CDMPConfig(width_rule="wide")
    with pytest.raises(ValueError, match="alpha_z"):
        CDMPConfig(alpha_z=-1.0)
    with pytest.raises(ValueError, match="n_basis"):
        CDMPConfig(n_basis=1)


def test_paper_width_rule_also_reproduces():
    t, p, q = smooth_demo()
    dmp = CDMP(CDMPConfig(width_rule="paper"))
    traj = dmp.integrate(dmp.fit(t, p, q))
    assert np.sqrt(np.mean(np.sum((traj.positions - p) ** 2, axis=-1))) < 1e-3


# ----------------------------------------------------------------------------- bad input
def test_bad_theta_is_refused():
    layout = DEFAULT_LAYOUT
    theta = random_thetas(1)[0]
    for bad, message in ((np.nan, "NaN or inf"), (np.inf, "NaN or inf")):
        broken = theta.copy()
        broken[3] = bad
        with pytest.raises(ValueError, match=message):
            layout.to_full(broken)
    with pytest.raises(ValueError, match="shape"):
        layout.to_full(theta[:-1])
    for tau in (0.0, -0.5):
        broken = theta.copy()
        broken[layout.tau] = tau
        with pytest.raises(ValueError, match="tau"):
            layout.to_full(broken)


def test_bad_full_vectors_are_refused():
    vector = DEFAULT_LAYOUT.to_full(random_thetas(1)[0]).to_vector()
    with pytest.raises(ValueError, match="shape"):
        CDMPParams.from_vector(vector[:-1])
    broken = vector.copy()
    broken[3:7] = 0.0
    with pytest.raises(ValueError, match="degenerate"):
        CDMPParams.from_vector(broken)
    broken = vector.copy()
    broken[3:7] *= 1.5
    with pytest.raises(ValueError, match="not unit norm"):
        CDMPParams.from_vector(broken)
    broken = vector.copy()
    broken[-2] = np.nan
    with pytest.raises(ValueError, match="goal_quaternion contains NaN"):
        CDMPParams.from_vector(broken)
    broken = vector.copy()
    broken[7 + 150] = -1.0  # tau
    with pytest.raises(ValueError, match="tau"):
        CDMPParams.from_vector(broken)


def test_bad_demonstrations_are_refused():
    dmp = CDMP()
    t, p, q = smooth_demo()
    with pytest.raises(ValueError, match="strictly increasing"):
        dmp.fit(t[::-1], p, q)
    t_repeat = t.copy()
    t_repeat[10] = t_repeat[9]
    with pytest.raises(ValueError, match="strictly increasing"):
        dmp.fit(t_repeat, p, q)
    p_nan = p.copy()
    p_nan[5, 1] = np.nan
    with pytest.raises(ValueError, match="positions contains NaN"):
        dmp.fit(t, p_nan, q)
    q_bad = q.copy()
    q_bad[7] *= 2.0
    with pytest.raises(ValueError, match="not unit norm"):
        dmp.fit(t, p, q_bad)
    q_zero = q.copy()
    q_zero[7] = 0.0
    with pytest.raises(ValueError, match="degenerate"):
        dmp.fit(t, p, q_zero)
    with pytest.raises(ValueError, match="positions must have shape"):
        dmp.fit(t, p[:-1], q)


def test_bad_integration_arguments_are_refused():
    dmp = CDMP()
    params = dmp.fit(*smooth_demo())
    with pytest.raises(ValueError, match="dt"):
        dmp.integrate(params, dt=0.0)
    with pytest.raises(ValueError, match="duration"):
        dmp.integrate(params, duration=float("nan"))
    with pytest.raises(ValueError, match="N = 25"):
        CDMP(CDMPConfig(n_basis=10)).integrate(params)

"""Robot model (redres_core.model) against a closed-form planar nR derivation.

The reference model is derived here from first principles, independently of Pinocchio:
a planar serial arm of uniform rods, link i of length L_i and mass m_i, centre of mass at
dc_i = frac_i * L_i along the link, rotational inertia I_i = m_i L_i^2 / 12 about the COM
(axis z, normal to the plane), gravity g along -y of the base.

With absolute link angles theta_i = q_1 + ... + q_i:

    p_ci = sum_{j<i} L_j (cos theta_j, sin theta_j) + dc_i (cos theta_i, sin theta_i)
    omega_i = qdot_1 + ... + qdot_i

Lagrangian T - U with

    T = 1/2 sum_i [ m_i |Jc_i qdot|^2 + I_i (a_i . qdot)^2 ] = 1/2 qdot^T M(q) qdot
    U = sum_i m_i g y_ci

so M = sum_i m_i Jc_i^T Jc_i + I_i a_i a_i^T (Jc_i = d p_ci / dq, a_i = (1..1, 0..0)),
g(q) = dU/dq, and the Coriolis/centrifugal vector from the Christoffel symbols of M:

    c_i = sum_{j,k} 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qdot_j qdot_k.

dM/dq is taken by complex-step differentiation of the closed-form M (exact to rounding:
M is built from sin/cos and products only, so Im(M(q + i h e_k)) / h = dM/dq_k + O(h^2)).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from redres_core import params as rparams
from redres_core.errors import ModelError
from redres_core.model import ArmParams, Robot, planar_arm_urdf, robot_from_params

HYP = settings(deadline=None, max_examples=150, derandomize=True, database=None)

# (lengths, masses, com fractions, g): the seed's arm and two non-default arms.
ARMS = [
    ((1.0, 1.0, 1.0), (10.0, 10.0, 10.0), (0.5, 0.5, 0.5), 9.81),
    ((0.7, 1.3, 0.45), (3.0, 8.0, 1.5), (0.5, 0.5, 0.5), 9.81),
    ((1.2, 0.35, 0.9), (0.8, 12.0, 4.0), (0.3, 0.65, 0.9), 3.7),
]


# ----------------------------------------------------------------------------------
# closed-form reference (works for real or complex q, for complex-step derivatives)
# ----------------------------------------------------------------------------------
class ClosedFormArm:
    def __init__(self, lengths, masses, fracs, g):
        self.L = np.asarray(lengths, dtype=float)
        self.m = np.asarray(masses, dtype=float)
        self.dc = self.L * np.asarray(fracs, dtype=float)
        self.I = self.m * self.L**2 / 12.0
        self.g = float(g)
        self.n = len(self.L)

    def com_jacobian(self, q, i):
        """d p_ci / dq, shape (2, n)."""
        th = np.cumsum(q)
        Jc = np.zeros((2, self.n), dtype=np.result_type(q, float))
        for col in range(i + 1):
            for j in range(col, i):
                Jc[0, col] += -self.L[j] * np.sin(th[j])
                Jc[1, col] += self.L[j] * np.cos(th[j])
            Jc[0, col] += -self.dc[i] * np.sin(th[i])
            Jc[1, col] += self.dc[i] * np.cos(th[i])
        return Jc

    def com(self, q, i):
        th = np.cumsum(q)
        x = sum(self.L[j] * np.cos(th[j]) for j in range(i)) + self.dc[i] * np.cos(th[i])
        y = sum(self.L[j] * np.sin(th[j]) for j in range(i)) + self.dc[i] * np.sin(th[i])
        return x, y

    def M(self, q):
        M = np.zeros((self.n, self.n), dtype=np.result_type(q, float))
        for i in range(self.n):
            Jc = self.com_jacobian(q, i)
            a = np.array([1.0] * (i + 1) + [0.0] * (self.n - i - 1))
            M = M + self.m[i] * Jc.T @ Jc + self.I[i] * np.outer(a, a)
        return M

    def dM(self, q, h=1e-30):
        """dM[k] = dM/dq_k by complex step."""
        out = []
        for k in range(self.n):
            e = np.zeros(self.n)
            e[k] = 1.0
            out.append(np.imag(self.M(q + 1j * h * e)) / h)
        return out

    def coriolis(self, q, v):
        dM = self.dM(q)
        c = np.zeros(self.n)
        for i in range(self.n):
            for j in range(self.n):
                for k in range(self.n):
                    gamma = 0.5 * (dM[k][i, j] + dM[j][i, k] - dM[i][j, k])
                    c[i] += gamma * v[j] * v[k]
        return c

    def potential(self, q):
        return sum(self.m[i] * self.g * self.com(q, i)[1] for i in range(self.n))

    def gravity(self, q):
        # dU/dq_l = sum_i m_i g d y_ci / dq_l
        return sum(self.m[i] * self.g * self.com_jacobian(q, i)[1] for i in range(self.n))

    def kinetic(self, q, v):
        return 0.5 * v @ self.M(q) @ v

    def fk(self, q):
        th = np.cumsum(q)
        return np.array([np.sum(self.L * np.cos(th)), np.sum(self.L * np.sin(th))])

    def jacobian(self, q):
        th = np.cumsum(q)
        J = np.zeros((2, self.n))
        for col in range(self.n):
            J[0, col] = -np.sum(self.L[col:] * np.sin(th[col:]))
            J[1, col] = np.sum(self.L[col:] * np.cos(th[col:]))
        return J

    def dJv(self, q, v):
        # d^2/dt^2 f along qddot = 0: -sum_i L_i thetadot_i^2 (cos theta_i, sin theta_i)
        th, thd = np.cumsum(q), np.cumsum(v)
        return -np.array([np.sum(self.L * thd**2 * np.cos(th)),
                          np.sum(self.L * thd**2 * np.sin(th))])


def make_robot(lengths, masses, fracs, g, *, gravity=True) -> Robot:
    p = rparams.defaults()
    p["robot.link_lengths"] = list(lengths)
    p["robot.link_masses"] = list(masses)
    p["robot.com_fractions"] = list(fracs)
    p["g"] = float(g)
    p["gravity"] = gravity
    return robot_from_params(p)


def rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


angles = st.lists(st.floats(-math.pi, math.pi, allow_nan=False), min_size=3, max_size=3)
speeds = st.lists(st.floats(-5.0, 5.0, allow_nan=False), min_size=3, max_size=3)


@pytest.fixture(scope="module")
def seed_robot() -> Robot:
    return make_robot(*ARMS[0])


# ----------------------------------------------------------------------------------
# inertia matrix
# ----------------------------------------------------------------------------------
@HYP
@given(q=st.lists(st.floats(-20.0, 20.0, allow_nan=False), min_size=3, max_size=3))
def test_mass_matrix_symmetric_positive_definite(q):
    robot = make_robot(*ARMS[0])
    M = robot.M(np.array(q))
    assert np.array_equal(M, M.T)
    w = np.linalg.eigvalsh(M)
    assert w[0] > 0.0
    # Cholesky succeeds (numerically PD, not just barely)
    np.linalg.cholesky(M)
    # well away from round-off: M >= the block of rotational inertias, which is PD, so
    # its eigenvalues cannot approach eps * ||M|| (the seed arm has kappa(M) < 1e3)
    assert w[0] > 1e-6 * w[-1]


def test_mass_matrix_spd_many_configs_all_arms():
    rng = np.random.default_rng(7)
    for arm in ARMS:
        robot = make_robot(*arm)
        for _ in range(200):
            q = rng.uniform(-2 * math.pi, 2 * math.pi, 3)
            M = robot.M(q)
            assert np.array_equal(M, M.T)
            assert np.linalg.eigvalsh(M)[0] > 0.0


@pytest.mark.parametrize("arm", ARMS, ids=["seed", "uneven", "uneven_com"])
def test_M_c_g_against_closed_form(arm):
    cf = ClosedFormArm(*arm)
    robot = make_robot(*arm, gravity=True)
    robot0 = make_robot(*arm, gravity=False)
    rng = np.random.default_rng(11)
    for _ in range(40):
        q = rng.uniform(-math.pi, math.pi, 3)
        v = rng.normal(0.0, 2.0, 3)
        M_ref = cf.M(q)
        assert rel(robot.M(q), M_ref) < 1e-12
        g_ref = cf.gravity(q)
        c_ref = cf.coriolis(q, v)
        assert rel(robot.gravity(q), g_ref) < 1e-12
        assert np.all(robot0.gravity(q) == 0.0)
        # c = nle with gravity off, and = nle - g with gravity on
        assert rel(robot0.nle(q, v), c_ref) < 1e-10
        assert rel(robot.nle(q, v) - robot.gravity(q), c_ref) < 1e-10
        assert rel(robot.nle(q, v), c_ref + g_ref) < 1e-10
        # nle at v = 0 is gravity alone; c is quadratic in v
        assert rel(robot.nle(q, np.zeros(3)), g_ref) < 1e-12
        assert rel(robot0.nle(q, 3.0 * v), 9.0 * c_ref) < 1e-10


@HYP
@given(q=angles, v=speeds)
def test_coriolis_closed_form_hypothesis(q, v):
    arm = ARMS[2]
    cf = ClosedFormArm(*arm)
    robot0 = make_robot(*arm, gravity=False)
    q, v = np.array(q), np.array(v)
    c_ref = cf.coriolis(q, v)
    got = robot0.nle(q, v)
    assert np.linalg.norm(got - c_ref) <= 1e-10 * max(1.0, np.linalg.norm(c_ref))


def test_skew_symmetry_of_Mdot_minus_2C():
    """Passivity: v^T (Mdot - 2C) v = 0, i.e. v^T c = 1/2 v^T Mdot v."""
    arm = ARMS[1]
    cf = ClosedFormArm(*arm)
    robot0 = make_robot(*arm, gravity=False)
    rng = np.random.default_rng(5)
    for _ in range(20):
        q, v = rng.uniform(-3, 3, 3), rng.normal(0, 2, 3)
        Mdot = sum(dMk * vk for dMk, vk in zip(cf.dM(q), v))
        lhs = v @ robot0.nle(q, v)
        rhs = 0.5 * v @ Mdot @ v
        assert abs(lhs - rhs) <= 1e-10 * max(1.0, abs(rhs))


def test_aba_is_inverse_of_closed_form_dynamics():
    arm = ARMS[2]
    cf = ClosedFormArm(*arm)
    robot = make_robot(*arm)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, v, tau = rng.uniform(-3, 3, 3), rng.normal(0, 2, 3), rng.normal(0, 50, 3)
        a_ref = np.linalg.solve(cf.M(q), tau - cf.coriolis(q, v) - cf.gravity(q))
        assert rel(robot.aba(q, v, tau), a_ref) < 1e-10


def test_energy_against_closed_form():
    arm = ARMS[2]
    cf = ClosedFormArm(*arm)
    robot = make_robot(*arm)
    rng = np.random.default_rng(4)
    q_ref = rng.uniform(-3, 3, 3)
    for _ in range(20):
        q, v = rng.uniform(-3, 3, 3), rng.normal(0, 2, 3)
        kin, pot = robot.energy(q, v)
        assert abs(kin - cf.kinetic(q, v)) <= 1e-12 * max(1.0, cf.kinetic(q, v))
        # potential up to an additive constant
        dpot = pot - robot.energy(q_ref, v)[1]
        dpot_ref = cf.potential(q) - cf.potential(q_ref)
        assert abs(dpot - dpot_ref) <= 1e-11 * max(1.0, abs(dpot_ref))


# ----------------------------------------------------------------------------------
# kinematics
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("arm", ARMS, ids=["seed", "uneven", "uneven_com"])
def test_forward_kinematics_and_jacobian_closed_form(arm):
    cf = ClosedFormArm(*arm)
    robot = make_robot(*arm)
    rng = np.random.default_rng(21)
    for _ in range(50):
        q = rng.uniform(-math.pi, math.pi, 3)
        v = rng.normal(0, 2, 3)
        assert np.allclose(robot.ee_position(q), cf.fk(q), rtol=0, atol=1e-13)
        assert np.allclose(robot.jacobian(q), cf.jacobian(q), rtol=0, atol=1e-13)
        assert np.allclose(robot.dJv(q, v), cf.dJv(q, v), rtol=0,
                           atol=1e-12 * max(1.0, np.linalg.norm(cf.dJv(q, v))))


def test_seed_start_points():
    robot = make_robot(*ARMS[0])
    # linear path start, seed 4.2: ((1+sqrt3)/2, (3+sqrt3)/2) = (1.3660, 2.3660)
    r = robot.ee_position(np.full(3, math.pi / 6))
    assert np.allclose(r, [(1 + math.sqrt(3)) / 2, (3 + math.sqrt(3)) / 2], atol=1e-14)
    # circle start, seed 4.3: (2, 1)
    assert np.allclose(robot.ee_position(np.array([0.0, 0.0, math.pi / 2])), [2.0, 1.0],
                       atol=1e-14)
    # stretched arm
    assert np.allclose(robot.ee_position(np.zeros(3)), [3.0, 0.0], atol=1e-15)


def test_jacobian_and_drift_against_finite_differences():
    arm = ARMS[1]
    robot = make_robot(*arm)
    rng = np.random.default_rng(8)
    h = 1e-6
    for _ in range(30):
        q, v = rng.uniform(-3, 3, 3), rng.normal(0, 2, 3)
        # J by central differences of f, column by column
        J_fd = np.column_stack([
            (robot.ee_position(q + h * e) - robot.ee_position(q - h * e)) / (2 * h)
            for e in np.eye(3)])
        J = robot.jacobian(q)
        assert np.abs(J - J_fd).max() < 1e-8
        # J'v = d/dt [J(q + t v)] v at t = 0
        hh = 1e-5
        dJv_fd = (robot.jacobian(q + hh * v) - robot.jacobian(q - hh * v)) / (2 * hh) @ v
        scale = max(1.0, np.linalg.norm(dJv_fd))
        assert np.linalg.norm(robot.dJv(q, v) - dJv_fd) < 1e-7 * scale
        # and = d^2/dt^2 f(q + t v) (second central difference; coarser step)
        h2 = 1e-4
        d2f = (robot.ee_position(q + h2 * v) - 2 * robot.ee_position(q)
               + robot.ee_position(q - h2 * v)) / h2**2
        assert np.linalg.norm(robot.dJv(q, v) - d2f) < 1e-5 * scale
        # Terms (one pass) agrees with the separate calls
        terms = robot.terms(q, v)
        assert np.array_equal(terms.J, J)
        assert np.allclose(terms.dJv, robot.dJv(q, v), rtol=0, atol=1e-13 * scale)
        assert np.linalg.norm(terms.dJv - dJv_fd) < 1e-7 * scale
        assert np.allclose(terms.r, robot.ee_position(q), rtol=0, atol=1e-15)
        assert np.allclose(terms.M, robot.M(q), rtol=0, atol=1e-13)
        assert np.allclose(terms.nle, robot.nle(q, v), rtol=0,
                           atol=1e-12 * max(1.0, np.linalg.norm(robot.nle(q, v))))
        assert np.array_equal(terms.M, terms.M.T)


def test_terms_drift_is_not_just_a_copy_of_zero():
    """dJv must vary with v quadratically (guards against a constant/zero drift)."""
    robot = make_robot(*ARMS[0])
    q, v = np.array([0.3, 0.4, -0.2]), np.array([1.0, -0.5, 2.0])
    d1 = robot.terms(q, v).dJv
    d2 = robot.terms(q, 2 * v).dJv
    assert np.linalg.norm(d1) > 1.0
    assert np.allclose(d2, 4 * d1, rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------------------
# construction and errors
# ----------------------------------------------------------------------------------
def test_copy_has_own_data():
    robot = make_robot(*ARMS[0])
    clone = robot.copy()
    assert clone.data is not robot.data
    q = np.array([0.1, 0.2, 0.3])
    assert np.array_equal(clone.M(q), robot.M(q))


def test_gravity_off_means_no_gravity():
    p = rparams.defaults()
    p["gravity"] = False
    robot = robot_from_params(p)
    q = np.array([0.4, -0.3, 1.0])
    assert np.all(robot.gravity(q) == 0.0)
    assert robot.energy(q, np.zeros(3)) == (0.0, 0.0)


def test_model_errors():
    with pytest.raises(ModelError):
        ArmParams((1.0, 1.0), (1.0, 1.0, 1.0), (0.5, 0.5, 0.5), (1.0, 1.0, 1.0))
    urdf = planar_arm_urdf(ArmParams((1.0,) * 3, (1.0,) * 3, (0.5,) * 3, (10.0,) * 3))
    with pytest.raises(ModelError, match="tool0"):
        Robot(urdf, ee_frame="tool0")
    with pytest.raises(ModelError):
        Robot("<robot name='x'><link name='a'/>", ee_frame="ee")
    p = rparams.defaults()
    p["robot.urdf"] = "/nonexistent/arm.urdf"
    with pytest.raises(ModelError, match="nonexistent"):
        robot_from_params(p)


def test_effort_limits_from_params():
    p = rparams.defaults()
    p["robot.effort_limits"] = [5.0, 6.0, 7.0]
    robot = robot_from_params(p)
    assert np.array_equal(robot.effort_limits, [5.0, 6.0, 7.0])

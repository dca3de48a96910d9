r"""The torque law (redres_core.law): constraint, optimality, null-space damping, J#.

Every check is a mathematical identity of the seed's section 2, evaluated on the model's
own M, J, n at random states, or a comparison against an independent evaluation
(numpy formulas at moderate k, mpmath at 100 digits for any k). Nothing is compared with
numbers taken from the code's output.

Run with ``-s`` to see the mpmath error table of the weighted pseudoinverse.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from redres_core import exact
from redres_core import params as rparams
from redres_core.errors import LawError
from redres_core.law import (
    Controller,
    LawConfig,
    Reference,
    compute_torque,
    eig_sym,
    matrix_power_sym,
    weighted_pinv,
)
from redres_core.model import Robot, robot_from_params

EPS = np.finfo(float).eps
K_VALUES = (-3.0, -1.0, 0.0, 1.0, 2.0, 5.0, 20.0)
SEED_Q0S = (np.full(3, math.pi / 6), np.array([0.0, 0.0, math.pi / 2]))


def make_robot(gravity: bool = True) -> Robot:
    p = rparams.defaults()
    p["gravity"] = gravity
    return robot_from_params(p)


@pytest.fixture(scope="module")
def robots() -> dict[bool, Robot]:
    return {True: make_robot(True), False: make_robot(False)}


def random_states(n: int, seed: int):
    """Seed q0s plus random configurations, random velocities and references."""
    rng = np.random.default_rng(seed)
    qs = list(SEED_Q0S) + [rng.uniform(-math.pi, math.pi, 3) for _ in range(n)]
    for q in qs:
        v = rng.normal(0.0, 1.5, 3)
        yield q, v, rng


def random_ref(r: np.ndarray, rng) -> Reference:
    return Reference(rd=r + rng.normal(0.0, 0.05, 2), rd_dot=rng.normal(0.0, 0.5, 2),
                     rd_ddot=rng.normal(0.0, 2.0, 2))


def np_power(M: np.ndarray, p: float) -> np.ndarray:
    """M^p by numpy's eigh (independent of the law's LAPACK dsyevd call path)."""
    w, U = np.linalg.eigh(M)
    return (U * w**p) @ U.T


def null_basis(J: np.ndarray) -> np.ndarray:
    """Orthonormal basis of null(J), from numpy's SVD (n x (n - m))."""
    _, _, vt = np.linalg.svd(J)
    return vt[J.shape[0]:].T


# ----------------------------------------------------------------------------------
# the task constraint J qdd = rdd_cmd - J'v, with qdd = ABA(q, v, tau)
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("k", K_VALUES)
@pytest.mark.parametrize("gravity", [True, False], ids=["g", "nog"])
@pytest.mark.parametrize("damping", [True, False], ids=["damp", "nodamp"])
def test_law_achieves_commanded_task_acceleration(robots, k, gravity, damping):
    robot = robots[gravity]
    cfg = LawConfig(k=k, damping=damping)
    worst = 0.0
    for q, v, rng in random_states(12, seed=100 + int(k)):
        terms = robot.terms(q, v)
        ref = random_ref(terms.r, rng)
        out = compute_torque(terms, v, ref, cfg)
        # the PD of the seed (with its K_D typo fixed to K_P on the position error)
        J = robot.jacobian(q)
        rdd_pd = (ref.rd_ddot + cfg.kd * (ref.rd_dot - J @ v)
                  + cfg.kp * (ref.rd - robot.ee_position(q)))
        assert np.allclose(out.rdd_cmd, rdd_pd, rtol=1e-12, atol=1e-9)
        qdd = robot.aba(q, v, out.tau)                  # the plant's forward dynamics
        lhs = J @ qdd
        rhs = out.rdd_cmd - robot.dJv(q, v)
        scale = max(np.linalg.norm(out.rdd_cmd), np.linalg.norm(robot.dJv(q, v)), 1.0)
        worst = max(worst, float(np.linalg.norm(lhs - rhs) / scale))
        assert np.isfinite(out.tau).all()
        assert out.task_error == pytest.approx(np.linalg.norm(ref.rd - terms.r), rel=1e-12)
    assert worst < 1e-9, f"k={k}: relative constraint violation {worst:.3g}"


@pytest.mark.parametrize("k", (-1.0, 0.0, 1.0, 2.0, 5.0))
def test_literal_method_agrees_where_well_conditioned(robots, k):
    robot = robots[True]
    for q, v, rng in random_states(6, seed=7):
        terms = robot.terms(q, v)
        ref = random_ref(terms.r, rng)
        rob = compute_torque(terms, v, ref, LawConfig(k=k, pinv="robust"))
        lit = compute_torque(terms, v, ref, LawConfig(k=k, pinv="literal"))
        # literal error ~ cond(G) eps; at these k and states cond(G) eps << 1
        assert rob.cond * EPS < 1e-6
        tol = 100.0 * rob.cond * EPS
        assert np.linalg.norm(lit.tau - rob.tau) <= tol * np.linalg.norm(rob.tau)


# ----------------------------------------------------------------------------------
# optimality: tau minimises 1/2 ||tau - tau0||^2_{M^-k} over the feasible torques
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("k", (-1.0, 0.0, 1.0, 2.0, 3.5))
@pytest.mark.parametrize("damping", [True, False], ids=["damp", "nodamp"])
def test_torque_is_the_weighted_minimum_norm_solution(robots, k, damping):
    """Feasible torques are tau + M z with J z = 0; KKT: z^T M^(1-k) (tau - tau0) = 0."""
    robot = robots[True]
    cfg = LawConfig(k=k, damping=damping)
    for q, v, rng in random_states(6, seed=31):
        terms = robot.terms(q, v)
        out = compute_torque(terms, v, random_ref(terms.r, rng), cfg)
        M = terms.M
        tau0 = -M @ (cfg.kd_null * v) if damping else np.zeros(3)
        N = null_basis(terms.J)
        Wk = np_power(M, -k)
        grad = N.T @ M @ Wk @ (out.tau - tau0)
        scale = np.linalg.norm(M @ Wk, 2) * np.linalg.norm(out.tau - tau0)
        assert np.linalg.norm(grad) <= 1e-11 * scale

        def H(tau, tau0=tau0, Wk=Wk):
            d = tau - tau0
            return 0.5 * d @ Wk @ d

        base = H(out.tau)
        for _ in range(5):
            z = N @ rng.normal(size=N.shape[1])
            for eps in (1e-3, 1e-1, 1.0):
                assert H(out.tau + eps * M @ z) >= base * (1 - 1e-12)


# ----------------------------------------------------------------------------------
# the damping term lies in the dynamically consistent null space
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("k", (-3.0, -1.0, 0.0, 1.0, 2.0, 5.0, 20.0))
def test_damping_torque_in_dynamically_consistent_null_space(robots, k):
    robot = robots[True]
    for q, v, rng in random_states(8, seed=55):
        terms = robot.terms(q, v)
        ref = random_ref(terms.r, rng)
        on = compute_torque(terms, v, ref, LawConfig(k=k, damping=True))
        off = compute_torque(terms, v, ref, LawConfig(k=k, damping=False))
        dtau = on.tau - off.tau
        # changes the joint acceleration by M^-1 dtau, which J maps to nothing
        dqdd = robot.aba(q, v, on.tau) - robot.aba(q, v, off.tau)
        assert np.allclose(dqdd, np.linalg.solve(terms.M, dtau), rtol=1e-9,
                           atol=1e-9 * np.linalg.norm(dqdd))
        assert np.linalg.norm(terms.J @ dqdd) <= 1e-9 * max(
            np.linalg.norm(terms.J, 2) * np.linalg.norm(dqdd), 1e-12)
        # and it is M (I - J# J) M^-1 tau0 with tau0 = -M K^_D v, exactly
        J_sharp = weighted_pinv(terms.J, terms.M, k).J_sharp
        tau0 = -terms.M @ (LawConfig().kd_null * v)
        expect = terms.M @ (np.eye(3) - J_sharp @ terms.J) @ np.linalg.solve(terms.M, tau0)
        assert np.linalg.norm(dtau - expect) <= 1e-11 * max(np.linalg.norm(tau0), 1e-12)
        # the damping does something (v != 0, null space nontrivial)
        assert np.linalg.norm(dtau) > 1e-6 * np.linalg.norm(tau0)


def test_damping_is_independent_weighting_check_k1(robots):
    """For k = 1 the projector is the dynamically consistent one of Khatib:
    I - J#J with J# = M^-1 J^T (J M^-1 J^T)^-1, so M(I - J#J)M^-1 = I - J^T Jbar^T."""
    robot = robots[True]
    for q, v, rng in random_states(5, seed=9):
        terms = robot.terms(q, v)
        ref = random_ref(terms.r, rng)
        on = compute_torque(terms, v, ref, LawConfig(k=1.0, damping=True))
        off = compute_torque(terms, v, ref, LawConfig(k=1.0, damping=False))
        M, J = terms.M, terms.J
        Minv = np.linalg.inv(M)
        Lam = np.linalg.inv(J @ Minv @ J.T)            # task-space inertia
        Jbar = Minv @ J.T @ Lam                          # dynamically consistent inverse
        tau0 = -M @ (LawConfig().kd_null * v)
        expect = (np.eye(3) - J.T @ Jbar.T) @ tau0
        assert np.allclose(on.tau - off.tau, expect, rtol=0,
                           atol=1e-11 * np.linalg.norm(tau0))


# ----------------------------------------------------------------------------------
# the weighted pseudoinverse J# = M^(k-2) J^T (J M^(k-2) J^T)^-1
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("k", K_VALUES)
def test_weighted_pinv_is_a_right_inverse(robots, k):
    robot = robots[True]
    for q, _, _ in random_states(10, seed=77):
        M, J = robot.M(q), robot.jacobian(q)
        res = weighted_pinv(J, M, k)
        Js = res.J_sharp
        assert Js.shape == (3, 2)
        assert np.abs(J @ Js - np.eye(2)).max() < 1e-12           # J J# = I
        assert np.abs(J @ Js @ J - J).max() < 1e-12               # generalized inverse
        # the reported conditioning is cond(J M^(k-2) J^T), and sigma_ratio its 1/sqrt
        assert res.sigma_ratio == pytest.approx(1.0 / math.sqrt(res.cond), rel=1e-12)
        if res.cond < 1e8:
            G = J @ np_power(M, k - 2.0) @ J.T
            assert res.cond == pytest.approx(np.linalg.cond(G), rel=1e-6)


# Extreme k (-3, 20) are left out of this float check on purpose: there the KKT residual
# N^T M^(2-k) J# is ill-posed in float64 -- even the correctly rounded exact J# (from
# mpmath) leaves a residual of 1e1..1e3 relative to its terms at k = 20, because
# M^(2-k) amplifies the rounding of J# along M's small-eigenvalue direction by
# kappa(M)^18. Those k are checked normwise against mpmath below.
@pytest.mark.parametrize("k", (-1.0, 0.0, 1.0, 2.0, 3.5, 5.0))
def test_weighted_pinv_minimises_the_weighted_norm(robots, k):
    """Column i of J# minimises x^T M^(2-k) x subject to J x = e_i: the weighted
    gradient M^(2-k) J# is orthogonal to null(J)."""
    robot = robots[True]
    for q, _, _ in random_states(10, seed=77):
        M, J = robot.M(q), robot.jacobian(q)
        Js = weighted_pinv(J, M, k).J_sharp
        n = np.cross(J[0], J[1])                                  # null(J), exactly
        Wi = np_power(M, 2.0 - k)
        grad = n @ Wi @ Js
        scale = np.linalg.norm(n) * np.linalg.norm(Wi @ Js)
        assert np.abs(grad).max() <= 1e-10 * scale
        # any other right inverse, J# + n c^T, has a larger weighted norm
        rng = np.random.default_rng(1)
        base = np.trace(Js.T @ Wi @ Js)
        for _ in range(5):
            other = Js + np.outer(n, rng.normal(size=2)) * 1e-3
            assert np.trace(other.T @ Wi @ other) > base


def test_weighted_pinv_special_cases(robots):
    """Against the textbook formulas (which are 'literal', so accurate to ~cond(G) eps)."""
    robot = robots[True]

    def close(got, ref, G):
        tol = 100.0 * np.linalg.cond(G) * EPS * np.abs(ref).max()
        return np.abs(got - ref).max() <= tol

    for q, _, _ in random_states(10, seed=78):
        M, J = robot.M(q), robot.jacobian(q)
        # k = 2: Euclidean (Moore-Penrose) pseudoinverse
        G2 = J @ J.T
        assert close(weighted_pinv(J, M, 2.0).J_sharp, np.linalg.pinv(J), G2)
        assert close(weighted_pinv(J, M, 2.0).J_sharp, J.T @ np.linalg.inv(G2), G2)
        # k = 1: M^-1 weighted (dynamically consistent)
        Mi = np.linalg.inv(M)
        G1 = J @ Mi @ J.T
        assert close(weighted_pinv(J, M, 1.0).J_sharp, Mi @ J.T @ np.linalg.inv(G1), G1)
        # k = 0: M^-2 weighted
        Mi2 = Mi @ Mi
        G0 = J @ Mi2 @ J.T
        assert close(weighted_pinv(J, M, 0.0).J_sharp, Mi2 @ J.T @ np.linalg.inv(G0), G0)
        # k = 3: M weighted
        G3 = J @ M @ J.T
        assert close(weighted_pinv(J, M, 3.0).J_sharp, M @ J.T @ np.linalg.inv(G3), G3)
        # J# is invariant under M -> alpha M (the weight's scale cancels), any k
        for k in (-3.0, 0.5, 20.0):
            a = weighted_pinv(J, M, k).J_sharp
            b = weighted_pinv(J, 1e3 * M, k).J_sharp
            assert np.abs(a - b).max() <= 1e-11 * np.abs(a).max()


def test_weighted_pinv_literal_matches_formula(robots):
    robot = robots[True]
    q = np.array([0.3, 1.1, -0.4])
    M, J = robot.M(q), robot.jacobian(q)
    for k in (-1.0, 0.0, 1.0, 2.0):
        W = np_power(M, k - 2.0)
        ref = W @ J.T @ np.linalg.inv(J @ W @ J.T)
        got = weighted_pinv(J, M, k, method="literal").J_sharp
        assert np.allclose(got, ref, rtol=0, atol=1e-10 * np.abs(ref).max())


# ----------------------------------------------------------------------------------
# matrix_power_sym
# ----------------------------------------------------------------------------------
MP60 = exact.context(60)


def mp_power(M: np.ndarray, p: float) -> Any:
    return exact.power_sym(MP60, exact.matrix(MP60, M), p)


def mp_rel_err(A: np.ndarray, R: Any) -> float:
    return float(MP60.mnorm(exact.matrix(MP60, A) - R, "f") / MP60.mnorm(R, "f"))


def test_matrix_power_sym_fractional_against_mpmath(robots):
    robot = robots[True]
    for q, _, _ in random_states(4, seed=12):
        M = robot.M(q)
        kappa = np.linalg.cond(M)
        for p in (0.5, -0.5, 1.0 / 3.0, 1.7, -2.3, -9.0, 9.0):
            got = matrix_power_sym(M, p)
            err = mp_rel_err(got, mp_power(M, p))
            # relative error of an eigen-power ~ |p| kappa(M)^? eps; 1e3 eps is generous
            # for kappa(M) ~ 1e2 and |p| <= 9 (measured: ~1e-15)
            assert err < 1e3 * EPS * max(1.0, abs(p)), (p, err, kappa)


def test_matrix_power_sym_fractional_against_scipy(robots):
    scipy_linalg = pytest.importorskip("scipy.linalg")
    robot = robots[True]
    # (scipy's Schur-Pade algorithm takes ~0.2 s per call: keep this one small)
    for q, _, _ in random_states(0, seed=13):
        M = robot.M(q)
        for p in (1.7, -2.3):
            ref = np.real(scipy_linalg.fractional_matrix_power(M, p))
            assert np.linalg.norm(matrix_power_sym(M, p) - ref) <= \
                1e-10 * np.linalg.norm(ref)


def test_matrix_power_sym_integer_and_algebra(robots):
    robot = robots[True]
    for q, _, _ in random_states(4, seed=14):
        M = robot.M(q)
        Mi = np.linalg.inv(M)
        for p in range(-3, 5):
            base = M if p >= 0 else Mi
            prod = np.eye(3)
            for _ in range(abs(p)):
                prod = prod @ base
            got = matrix_power_sym(M, float(p))
            assert np.linalg.norm(got - prod) <= 1e-12 * np.linalg.cond(M) ** 1 * \
                max(1, abs(p)) * np.linalg.norm(prod)
        half = matrix_power_sym(M, 0.5)
        assert np.allclose(half @ half, M, rtol=0, atol=1e-12 * np.linalg.norm(M))
        assert np.allclose(matrix_power_sym(M, 0.3) @ matrix_power_sym(M, 0.7), M,
                           rtol=0, atol=1e-12 * np.linalg.norm(M))
        assert np.allclose(matrix_power_sym(M, 0.0), np.eye(3), rtol=0, atol=1e-14)
        P = matrix_power_sym(M, 1.3)
        assert np.allclose(P, P.T, rtol=0, atol=1e-13 * np.linalg.norm(P))


# ----------------------------------------------------------------------------------
# mpmath arbitrary-precision reference (100 digits)
# ----------------------------------------------------------------------------------
MP_K = (-3.0, 0.0, 2.0, 20.0)


MP = exact.context(100)


def mpm(a: np.ndarray) -> Any:
    return exact.matrix(MP, a)


def mp_weighted_pinv(J: np.ndarray, M: np.ndarray, k: float) -> tuple[Any, Any]:
    """J# = M^(k-2) J^T (J M^(k-2) J^T)^-1 and cond(G), exactly from the float64 J, M."""
    Js, G = exact.weighted_pinv(MP, mpm(J), mpm(M), k)
    ev = sorted(MP.eigsy(G)[0])
    return Js, ev[-1] / ev[0]


def mp_law(terms, v, ref: Reference, cfg: LawConfig) -> Any:
    """The seed's final law, every term in 100 digits:
    tau = M (y + J# (b - J y)), b = rdd - J'v + J M^-1 n, y = -kd_null v (damping on)."""
    M, J = mpm(terms.M), mpm(terms.J)
    Js, _ = mp_weighted_pinv(terms.J, terms.M, cfg.k)
    vv = mpm(v)
    rdd = (mpm(ref.rd_ddot) + MP.diag(list(cfg.kd)) * (mpm(ref.rd_dot) - J * vv)
           + MP.diag(list(cfg.kp)) * (mpm(ref.rd) - mpm(terms.r)))
    b = rdd - mpm(terms.dJv) + J * MP.inverse(M) * mpm(terms.nle)
    y = -(MP.diag(list(cfg.kd_null)) * vv) if cfg.damping else MP.zeros(3, 1)
    return exact.law_torque(M, J, Js, b, y)


def mp_rel(A: np.ndarray, R: Any) -> float:
    if not np.isfinite(A).all():
        return math.nan
    return float(MP.mnorm(mpm(A) - R, "f") / MP.mnorm(R, "f"))


def test_against_mpmath_reference(robots):
    robot = robots[True]
    rng = np.random.default_rng(2024)
    configs = [("seed linear q0", SEED_Q0S[0]), ("seed circle q0", SEED_Q0S[1])]
    configs += [(f"random {i}", rng.uniform(-math.pi, math.pi, 3)) for i in range(4)]
    rows = []
    for name, q in configs:
        M, J = robot.M(q), robot.jacobian(q)
        v = rng.normal(0.0, 1.0, 3)
        terms = robot.terms(q, v)
        ref = random_ref(terms.r, rng)
        kappa_J, kappa_M = np.linalg.cond(J), np.linalg.cond(M)
        for k in MP_K:
            R, cond_mp = mp_weighted_pinv(J, M, k)
            rob = weighted_pinv(J, M, k, method="robust")
            lit = weighted_pinv(J, M, k, method="literal")
            e_rob, e_lit = mp_rel(rob.J_sharp, R), mp_rel(lit.J_sharp, R)
            cfg = LawConfig(k=k, damping=True)
            tau_ref = mp_law(terms, v, ref, cfg)
            t_rob = mp_rel(compute_torque(terms, v, ref, cfg).tau, tau_ref)
            t_lit = mp_rel(compute_torque(terms, v, ref,
                                          LawConfig(k=k, pinv="literal")).tau, tau_ref)
            rows.append(dict(name=name, q=q, k=k, cond=float(cond_mp),
                             cond_code=rob.cond, kJ=kappa_J, kM=kappa_M, e_rob=e_rob,
                             e_lit=e_lit,
                             t_rob=t_rob, t_lit=t_lit))

    print("\n\nWeighted pseudoinverse J# vs mpmath (100 digits), relative Frobenius error;"
          "\ntau: full law (gravity on, damping on) vs the seed's formula in mpmath.")
    print(f"{'config':15s} {'q':>22s} {'k':>4s} {'kappa(M)':>8s} {'cond(G)':>9s} "
          f"{'sqrt(c)eps':>10s} "
          f"{'J# robust':>10s} {'J# literal':>10s} {'tau robust':>10s} {'tau literal':>11s}")
    for r in rows:
        qs = "(" + ",".join(f"{x:+.2f}" for x in r["q"]) + ")"
        print(f"{r['name']:15s} {qs:>22s} {r['k']:4.0f} {r['kM']:8.1f} {r['cond']:9.2e} "
              f"{math.sqrt(r['cond']) * EPS:10.1e} {r['e_rob']:10.1e} {r['e_lit']:10.1e} "
              f"{r['t_rob']:10.1e} {r['t_lit']:11.1e}")
    print()

    for r in rows:
        # the code's cond is cond(J M^(k-2) J^T) (to ~1e-13; allow 1e-9)
        assert r["cond_code"] == pytest.approx(r["cond"], rel=1e-9)
        # Robust. The classical bound kappa(A) eps = sqrt(cond(G)) eps (up to 1e-3 at
        # k = 20) is far too pessimistic: robust factors A^T = D (J U)^T, whose rows are
        # graded by D and sorted largest first, and Householder reductions of such
        # row-graded matrices are row-wise backward stable (Powell-Reid, Cox-Higham), so
        # cond(G) does not enter at all. What remains is the conditioning of J# as a
        # function of the float64 M, through its eigenvalues raised to p = (k-2)/2:
        # relative condition ~ max(1, |p|) kappa(M). Measured over 1200 (q, k) samples
        # (k in -3..20, both the QR+SVD and the single-SVD versions of the code):
        # err <= 3.7 max(1,|p|) kappa(M) eps. The bound below is 30x (8x margin), plus
        # 1e-12 absolute (measured max here ~6e-14, with kappa(M) ~ 1e2).
        p = abs(r["k"] - 2.0) / 2.0
        assert r["e_rob"] <= 30.0 * max(1.0, p) * r["kM"] * EPS, r
        assert r["e_rob"] <= 1e-12, r
        assert r["kJ"] < 100.0
        # full law, robust: the same, plus the O(kappa(M) eps) of M^-1 n and the
        # products; measured <= ~5e-14
        assert r["t_rob"] <= 1e-11, r
        # Literal: error ~ cond(G) eps; where that is tiny, literal is accurate (this
        # shows the reference is measuring true error, not noise)...
        if r["cond"] * EPS < 1e-6:
            assert r["e_lit"] <= max(100.0 * r["cond"] * EPS, 1e-14), r
        # ... and where cond(G) >> 1/eps (k = 20 at the seed's q0s: 1e24+), it is
        # garbage: no correct digit, or NaN when G is numerically singular.
        if r["cond"] > 1e22:
            assert math.isnan(r["e_lit"]) or r["e_lit"] > 1e-3, r
            assert math.isnan(r["t_lit"]) or r["t_lit"] > 1e-4, r
    # the seed's q0s at k = 20 really are in the cond(G) >> 1/eps regime
    for r in rows:
        if r["k"] == 20.0 and r["name"].startswith("seed"):
            assert r["cond"] > 1e22


# ----------------------------------------------------------------------------------
# regularisation, errors, controller
# ----------------------------------------------------------------------------------
def test_regularization_off_when_threshold_below_ratio(robots):
    robot = robots[True]
    q, v = np.array([0.4, 0.9, -1.2]), np.array([0.3, -0.2, 0.5])
    terms = robot.terms(q, v)
    ref = Reference(rd=terms.r + 0.01, rd_dot=np.zeros(2), rd_ddot=np.zeros(2))
    exact = compute_torque(terms, v, ref, LawConfig(k=2.0))
    below = compute_torque(terms, v, ref, LawConfig(k=2.0,
                                                    regularization=0.5 * exact.sigma_ratio))
    assert np.array_equal(exact.tau, below.tau)
    # threshold above the ratio: damped least squares, the constraint no longer exact,
    # and J# shrinks (DLS never amplifies more than the exact inverse)
    reg = compute_torque(terms, v, ref, LawConfig(k=2.0, regularization=1.0))
    qdd = robot.aba(q, v, reg.tau)
    assert np.linalg.norm(terms.J @ qdd - (reg.rdd_cmd - terms.dJv)) > 1e-6
    a = weighted_pinv(terms.J, terms.M, 2.0).J_sharp
    b = weighted_pinv(terms.J, terms.M, 2.0, regularization=1.0).J_sharp
    assert np.linalg.norm(b, 2) < np.linalg.norm(a, 2)


def test_law_errors(robots):
    with pytest.raises(LawError):
        LawConfig(pinv="cholesky")
    with pytest.raises(LawError):
        LawConfig(k=math.nan)
    with pytest.raises(LawError):
        LawConfig(k=math.inf)
    with pytest.raises(LawError):
        eig_sym(np.diag([1.0, -1.0, 2.0]))
    with pytest.raises(LawError):
        eig_sym(np.zeros((3, 3)))
    robot = robots[True]
    M, J = robot.M(np.zeros(3) + 0.3), robot.jacobian(np.zeros(3) + 0.3)
    with pytest.raises(LawError):
        weighted_pinv(J, M, 2.0, method="qr")
    ctrl = Controller(robot, LawConfig())
    ref = Reference(rd=np.zeros(2), rd_dot=np.zeros(2), rd_ddot=np.zeros(2))
    with pytest.raises(LawError):
        ctrl.step(np.array([0.0, math.nan, 0.0]), np.zeros(3), ref)
    with pytest.raises(LawError):
        ctrl.step(np.zeros(3), np.array([math.inf, 0.0, 0.0]), ref)


def test_lawconfig_from_params():
    p = rparams.defaults()
    p.update({"k": 1.5, "kp": [10.0, 20.0], "kd": [1.0, 2.0], "kd_null": [3.0, 4.0, 5.0],
              "damping": False, "pinv": "literal", "regularization": 0.01})
    cfg = LawConfig.from_params(p)
    assert cfg.k == 1.5 and cfg.damping is False and cfg.pinv == "literal"
    assert np.array_equal(cfg.kp, [10.0, 20.0]) and np.array_equal(cfg.kd, [1.0, 2.0])
    assert np.array_equal(cfg.kd_null, [3.0, 4.0, 5.0]) and cfg.regularization == 0.01


def test_controller_step_equals_compute_torque(robots):
    robot = robots[True]
    ctrl = Controller(robot.copy(), LawConfig(k=0.5))
    q, v = np.array([0.2, 0.7, -0.3]), np.array([0.1, 0.0, -0.4])
    ref = Reference(rd=np.array([2.0, 1.0]), rd_dot=np.array([0.1, 0.2]),
                    rd_ddot=np.array([0.0, -1.0]))
    a = ctrl.step(q, v, ref)
    b = compute_torque(robot.terms(q, v), v, ref, LawConfig(k=0.5))
    assert np.array_equal(a.tau, b.tau)


# ----------------------------------------------------------------------------------
# one body per formula: the pieces both paths call, against the formulas written here
# ----------------------------------------------------------------------------------
def _pieces():
    from redres_core import _kernels
    both = [_kernels]                                        # compiled (if numba is on)
    plain = type("Plain", (), {n: staticmethod(_kernels.plain(getattr(_kernels, n)))
                               for n in ("task_pd", "rhs", "null_space_acc", "torque")})
    return both + [plain]


@pytest.mark.parametrize("pieces", _pieces(), ids=["kernel", "plain"])
def test_law_pieces_match_the_formulas(robots, pieces):
    for q, v, rng in random_states(6, seed=71):
        terms = robots[True].terms(q, v)
        M, J, n = terms.M, terms.J, terms.nle
        ref = random_ref(terms.r, rng)
        kp, kd, kdn = rng.uniform(1, 500, 2), rng.uniform(1, 50, 2), rng.uniform(1, 50, 3)
        rdd = (ref.rd_ddot + np.diag(kd) @ (ref.rd_dot - J @ v)
               + np.diag(kp) @ (ref.rd - terms.r))
        got = pieces.task_pd(ref.rd, ref.rd_dot, ref.rd_ddot, terms.r, J, v, kp, kd)
        np.testing.assert_allclose(got, rdd, rtol=1e-13, atol=1e-12)
        w, U = np.linalg.eigh(M)
        b = rdd - terms.dJv + J @ np.linalg.solve(M, n)
        np.testing.assert_allclose(pieces.rhs(rdd, terms.dJv, J, n, w, U), b,
                                   rtol=1e-12, atol=1e-10)
        tau0 = -M @ np.diag(kdn) @ v
        y = pieces.null_space_acc(kdn, v)
        np.testing.assert_allclose(y, np.linalg.solve(M, tau0), rtol=1e-10, atol=1e-10)
        Js = np.linalg.pinv(J)                         # any right inverse of J will do
        want = M @ Js @ b + M @ (np.eye(3) - Js @ J) @ np.linalg.solve(M, tau0)
        np.testing.assert_allclose(pieces.torque(M, Js, J, b, y, True), want,
                                   rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(pieces.torque(M, Js, J, b, y, False), M @ Js @ b,
                                   rtol=1e-12, atol=1e-10)


def test_literal_path_runs_the_kernel_pieces(robots, monkeypatch):
    """The literal path calls the shared pieces: break one and its torque changes."""
    from redres_core import law
    q, v = SEED_Q0S[0], np.array([0.3, -0.2, 0.1])
    terms = robots[True].terms(q, v)
    ref = Reference(rd=terms.r + 0.01, rd_dot=np.zeros(2), rd_ddot=np.zeros(2))
    cfg = LawConfig(k=1.0, pinv="literal")
    before = compute_torque(terms, v, ref, cfg).tau
    monkeypatch.setattr(law, "_null_space_acc", lambda kd_null, v: 0.0 * v)
    after = compute_torque(terms, v, ref, cfg).tau
    assert not np.allclose(before, after)
    off = compute_torque(terms, v, ref, LawConfig(k=1.0, pinv="literal", damping=False))
    np.testing.assert_allclose(after, off.tau, rtol=1e-12, atol=1e-12)


def test_lawconfig_is_the_schema_runtime_controller_params():
    import dataclasses

    from redres_core.sim import RUNTIME_CONTROLLER_PARAMS
    runtime = [s.name for s in rparams.SCHEMA_LIST
               if "redres_controller" in s.nodes and not s.read_only]
    assert list(RUNTIME_CONTROLLER_PARAMS) == runtime
    assert [f.name for f in dataclasses.fields(LawConfig)] == runtime
    cfg, ref = LawConfig(), rparams.defaults()
    for name in runtime:
        got = getattr(cfg, name)
        assert (list(got) if isinstance(got, np.ndarray) else got) == ref[name], name
    partial = LawConfig.from_params({"k": 0.5, "kd": [1.0, 2.0]})
    assert partial.k == 0.5 and list(partial.kd) == [1.0, 2.0]
    assert list(partial.kp) == ref["kp"] and partial.pinv == ref["pinv"]
    assert "pinv" in runtime and "gravity" not in runtime and "mode" not in runtime

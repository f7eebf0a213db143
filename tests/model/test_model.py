"""The model of SPEC (10)-(28): pseudo-inverse identities, time derivatives, coordinates.

Run with ``pytest -s`` to see the worst residual of every identity and the worst
finite-difference error of every derivative, per master/slave/task combination.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import redteleop
from redteleop.law.coordinates import ROTATION_ANGLE_LIMIT, jlog3_dot_into, jlog3_into, log3_into, skew_into
from redteleop.model import arm_structure as arm_projector


def log3(R):
    out = np.empty(3)
    log3_into(out, R)
    return out


def jlog3(w):
    out = np.empty((3, 3))
    jlog3_into(out, w, np.empty((3, 3)), np.empty((3, 3)))
    return out


def jlog3_dot(w, w_dot):
    W, WW, out = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    skew_into(W, w)
    WW[...] = W @ W
    jlog3_dot_into(out, w, w_dot, W, WW, np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)))
    return out

MARGIN = 0.05          # random configurations stay this fraction of the range inside the limits
SIGMA_SKIP = 1e-2      # configurations with sigma_min(J_f) below this are skipped (not counted)
N_IDENTITY = 200       # non-skipped configurations per combination for the identities
N_FD = 20              # non-skipped configurations per combination for the finite differences
MAX_DRAWS = 5          # draw at most MAX_DRAWS * wanted configurations before failing
TOL_IDENTITY = 1e-9    # residual / (natural scale * max(1, kappa)), see _identity_residuals
FD_STEP = 1e-6
TOL_FD = 1e-6


def fro(a: np.ndarray) -> float:
    return float(np.linalg.norm(a))


def nonsingular_samples(tele, rng, wanted: int):
    """``wanted`` random (q, v, snapshot) with sigma_min >= SIGMA_SKIP, and the number of
    skipped draws. Fails if the skip rate is absurd (the
    draw would not be testing the workspace any more).
    """
    samples, skipped = [], 0
    while len(samples) < wanted:
        assert len(samples) + skipped < MAX_DRAWS * wanted, (
            f"{tele}: only {len(samples)} of {len(samples) + skipped} random configurations "
            f"have sigma_min >= {SIGMA_SKIP}")
        q = tele.random_configuration(rng, MARGIN)
        v = rng.standard_normal(tele.nv)
        assert np.all(q >= tele.lower) and np.all(q <= tele.upper)
        snap = tele.compute(q, v, check=False)
        if snap.sigma_min < SIGMA_SKIP:
            skipped += 1
            continue
        samples.append((q, v, snap))
    return samples, skipped


def combo_id(tele) -> str:
    return f"{tele.master.name}-{tele.slave.name}-{tele.task}"


# -- (21)-(28): pseudo-inverse and projector identities ----------------------------------

IDENTITIES = [
    "(21)  Jf Jf+ = I",
    "(22a) Jf Jf+ Jf = Jf",
    "(22b) Jf+ Jf Jf+ = Jf+",
    "(22c) (Jf+ Jf)^T = Jf+ Jf",
    "(22d) (Jf Jf+)^T = Jf Jf+",
    "(23)  P P = P",
    "(24)  P^T = P",
    "(25)  Jf P = 0",
    "(26)  P Jf+ = 0",
    "(27)  P J_phi = J_phi",
    "      Jf+ = numpy pinv(Jf)",
]


def _identity_residuals(snap) -> dict[str, float]:
    """Each residual in the Frobenius norm, divided by the natural size of the identity's
    terms (||Jf||, ||Jf+||, ||J_phi|| or 1) times max(1, kappa), kappa = ||Jf+|| ||Jf||:
    the bound that rounding alone allows, in units of machine epsilon-ish."""
    Jf, Jp, P, Jphi = snap.Jf, snap.Jf_pinv, snap.P, snap.J_phi
    kappa = max(1.0, fro(Jp) * fro(Jf))
    I_task = np.eye(Jf.shape[0])
    JJp = Jf @ Jp
    JpJ = Jp @ Jf
    return {
        IDENTITIES[0]: fro(JJp - I_task) / kappa,
        IDENTITIES[1]: fro(JJp @ Jf - Jf) / (fro(Jf) * kappa),
        IDENTITIES[2]: fro(JpJ @ Jp - Jp) / (fro(Jp) * kappa),
        IDENTITIES[3]: fro(JpJ.T - JpJ) / kappa,
        IDENTITIES[4]: fro(JJp.T - JJp) / kappa,
        IDENTITIES[5]: fro(P @ P - P) / kappa,
        IDENTITIES[6]: fro(P.T - P) / kappa,
        IDENTITIES[7]: fro(Jf @ P) / (fro(Jf) * kappa),
        IDENTITIES[8]: fro(P @ Jp) / (fro(Jp) * kappa),
        IDENTITIES[9]: fro(P @ Jphi - Jphi) / (max(fro(Jphi), 1e-300) * kappa),
        IDENTITIES[10]: fro(Jp - np.linalg.pinv(Jf)) / (fro(Jp) * kappa),
    }


def test_pseudo_inverse_identities(tele, rng):
    samples, skipped = nonsingular_samples(tele, rng, N_IDENTITY)
    assert len(samples) >= N_IDENTITY
    worst = dict.fromkeys(IDENTITIES, 0.0)
    worst_at = {}
    for q, _v, snap in samples:
        # the projector block structure: P is 2n x 2n, J_phi too, both block diagonal
        assert snap.P.shape == (tele.nv, tele.nv) and snap.J_phi.shape == (tele.nv, tele.nv)
        assert snap.Jf_pinv.shape == (tele.nv, 2 * tele.m)
        for name, r in _identity_residuals(snap).items():
            if r > worst[name]:
                worst[name], worst_at[name] = r, q
    print(f"\n[{combo_id(tele)}] identities at {len(samples)} configurations "
          f"({skipped} skipped with sigma_min < {SIGMA_SKIP}); worst scaled residual:")
    for name in IDENTITIES:
        print(f"    {name:28s} {worst[name]:.2e}")
    bad = {k: r for k, r in worst.items() if not r < TOL_IDENTITY}
    assert not bad, f"identities violated (scaled residual > {TOL_IDENTITY}): {bad}; " \
                    f"e.g. at q = {worst_at[next(iter(bad))].tolist()}"


def test_null_space_is_empty_for_square_arms():
    """UR5 with the pose task is square (n = m = 6): its block of P must vanish."""
    tele = redteleop.Teleoperator("panda", "ur5", task="pose")
    rng = np.random.default_rng(7)
    samples, _ = nonsingular_samples(tele, rng, 10)
    for _, _, snap in samples:
        s = tele.slices[1]
        assert fro(snap.P[s, s]) < 1e-9 * max(1.0, fro(snap.Jf_pinv) * fro(snap.Jf))
        # the Panda's block is a projector of rank n - m = 1 (trace of a projector = rank)
        assert abs(np.trace(snap.P[tele.slices[0], tele.slices[0]]) - 1.0) < 1e-9


# -- time derivatives against central finite differences ---------------------------------

FD_QUANTITIES = [  # (name, finite-differenced attribute, analytic derivative attribute)
    ("Mdot = dM/dt", "M", "Mdot"),
    ("Jdot = dJ/dt", "J", "Jdot"),
    ("Jf_dot = dJf/dt", "Jf", "Jf_dot"),
    ("Jf_pinv_dot = dJf+/dt", "Jf_pinv", "Jf_pinv_dot"),
    ("xdot = J v = dx/dt", "x", "xdot"),
]


def rel_err(analytic: np.ndarray, fd: np.ndarray) -> float:
    return fro(analytic - fd) / max(fro(analytic), fro(fd), 1e-300)


def pose_angles(tele, snap) -> list[float]:
    if tele.task != "pose":
        return [0.0, 0.0]
    return [float(np.linalg.norm(snap.x[s][3:])) for s in tele.task_slices]


def test_time_derivatives_match_finite_differences(tele, rng):
    samples, skipped = [], 0
    while len(samples) < N_FD:
        batch, sk = nonsingular_samples(tele, rng, 1)
        skipped += sk
        q, v, snap = batch[0]
        # the pose coordinate is only accepted (compute(check=True)) below this angle
        if max(pose_angles(tele, snap)) > ROTATION_ANGLE_LIMIT:
            skipped += 1
            continue
        samples.append(batch[0])
    # plus the home pose and a point near it: rotation angles ~0, the Taylor branches of
    # log3 / jlog3 / jlog3_dot (angle < 1e-4, 1e-3)
    for q in (tele.q_home, tele.q_home + 1e-5 * rng.standard_normal(tele.nv)):
        v = rng.standard_normal(tele.nv)
        samples.append((q, v, tele.compute(q, v)))
    worst = {name: 0.0 for name, _, _ in FD_QUANTITIES}
    for q, v, snap in samples:
        plus = tele.compute(q + FD_STEP * v, v, check=False)
        minus = tele.compute(q - FD_STEP * v, v, check=False)
        for name, attr, dattr in FD_QUANTITIES:
            fd = (getattr(plus, attr) - getattr(minus, attr)) / (2 * FD_STEP)
            worst[name] = max(worst[name], rel_err(getattr(snap, dattr), fd))
    print(f"\n[{combo_id(tele)}] central differences (h = {FD_STEP:g}) at {len(samples)} "
          f"configurations ({skipped} skipped); worst ||analytic - FD|| / ||analytic||:")
    for name, _, _ in FD_QUANTITIES:
        print(f"    {name:28s} {worst[name]:.2e}")
    bad = {k: e for k, e in worst.items() if not e < TOL_FD}
    assert not bad, f"derivatives disagree with finite differences: {bad}"


def test_dynamics_terms_match_pinocchio(tele, rng):
    """nle = C v + g, both against Pinocchio's own nonLinearEffects; Minv M = I; (15)-(17)."""
    samples, _ = nonsingular_samples(tele, rng, N_FD)
    worst = {"nle = C v + g": 0.0, "nle = pin.nonLinearEffects": 0.0, "Minv M = I": 0.0,
             "M = pin.crba (+armature)": 0.0, "xdot = Jf theta_f": 0.0}
    for q, v, snap in samples:
        nle_cv = snap.C @ v + snap.g
        worst["nle = C v + g"] = max(worst["nle = C v + g"],
                                     fro(snap.nle - nle_cv) / max(1.0, fro(nle_cv)))
        for arm, s in zip(tele.arms, tele.slices):
            data = arm.model.createData()
            ref = pin.nonLinearEffects(arm.model, data, q[s], v[s])
            worst["nle = pin.nonLinearEffects"] = max(
                worst["nle = pin.nonLinearEffects"], fro(snap.nle[s] - ref) / max(1.0, fro(ref)))
            M_ref = pin.crba(arm.model, data, q[s])
            M_ref = np.triu(M_ref) + np.triu(M_ref, 1).T
            worst["M = pin.crba (+armature)"] = max(
                worst["M = pin.crba (+armature)"], fro(snap.M[s, s] - M_ref) / fro(M_ref))
            # the rotor inertia of the TOML is part of M
            assert np.all(np.diag(M_ref) >= arm.model.armature)
            assert np.allclose(arm.model.armature, arm.spec.armature)
        kappa_M = fro(snap.M) * fro(snap.Minv)
        worst["Minv M = I"] = max(worst["Minv M = I"],
                                  fro(snap.Minv @ snap.M - np.eye(tele.nv)) / kappa_M)
        assert np.allclose(snap.theta_f, snap.M @ v, rtol=1e-12, atol=1e-12)
        worst["xdot = Jf theta_f"] = max(
            worst["xdot = Jf theta_f"],
            fro(snap.Jf @ snap.theta_f - snap.xdot) / max(1e-300, fro(snap.xdot)))
    print(f"\n[{combo_id(tele)}] dynamics at {len(samples)} configurations; worst residual:")
    for name, r in worst.items():
        print(f"    {name:28s} {r:.2e}")
    bad = {k: r for k, r in worst.items() if not r < 1e-9}
    assert not bad, bad


def test_combined_model_is_both_arms(tele, rng):
    """Teleoperator.model (both arms in one Pinocchio model, what the control step and the
    plant call Pinocchio on): block diagonal M, C, g, aba and each arm's end-effector
    joint placement equal those of the arm's own model (to the summation order)."""
    model, data = tele.model, tele.model.createData()
    assert model.nv == tele.nv and model.nq == tele.nv
    assert np.array_equal(model.armature, np.concatenate([a.model.armature for a in tele.arms]))
    for _ in range(20):
        q = tele.random_configuration(rng, MARGIN)
        v, tau = rng.standard_normal(tele.nv), rng.standard_normal(tele.nv)
        a = pin.aba(model, data, q, v, tau).copy()
        C = pin.computeCoriolisMatrix(model, data, q, v).copy()
        M = pin.crba(model, data, q).copy()
        g = pin.computeGeneralizedGravity(model, data, q).copy()
        s1, s2 = tele.slices
        assert not np.any(M[s1, s2]) and not np.any(M[s2, s1]) and not np.any(C[s1, s2]) and not np.any(C[s2, s1])
        for arm, jid, s in zip(tele.arms, tele.joint_ids, tele.slices):
            d = arm.create_data()
            for mine, ref in ((a[s], pin.aba(arm.model, d, q[s], v[s], tau[s])),
                              (C[s, s], pin.computeCoriolisMatrix(arm.model, d, q[s], v[s])),
                              (M[s, s], pin.crba(arm.model, d, q[s])),
                              (g[s], pin.computeGeneralizedGravity(arm.model, d, q[s]))):
                assert fro(mine - ref) <= 1e-12 * max(1.0, fro(ref))
            parent = arm.model.frames[arm.frame_id].parentJoint
            assert np.allclose(data.oMi[jid].homogeneous, d.oMi[parent].homogeneous, rtol=0, atol=1e-14)
            assert model.names[jid].endswith(arm.model.names[parent])


# -- coordinates ---------------------------------------------------------------------------

#: rotation-vector magnitudes: tiny, both sides of the Taylor branches of log3 (1e-4) and
#: jlog3 (1e-3), and up to 3 rad (beyond ROTATION_ANGLE_LIMIT = pi - 0.2)
ANGLES = [1e-8, 1e-6, 1e-5, 9.9e-5, 1e-4, 1.01e-4, 5e-4, 9.99e-4, 1e-3, 1.001e-3, 3e-3,
          1e-2, 0.1, 0.5, 1.0, 2.0, 2.5, 2.9, 2.99]


def rotation_vectors(rng, extra: int = 200):
    dirs = rng.standard_normal((len(ANGLES) + extra, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    mags = np.concatenate([ANGLES, rng.uniform(0.0, 3.0, extra)])
    return dirs * mags[:, None]


def test_log3_matches_pinocchio(rng):
    worst = 0.0
    for w in rotation_vectors(rng):
        R = pin.exp3(w)
        ours, ref = log3(R), pin.log3(R)
        assert np.linalg.norm(ref - w) <= 1e-9 * max(np.linalg.norm(w), 1e-300) + 1e-15
        worst = max(worst, np.linalg.norm(ours - ref) / np.linalg.norm(ref))
    print(f"\nlog3 vs pinocchio.log3: worst relative error {worst:.2e}")
    assert worst < 1e-9


def test_jlog3_matches_pinocchio(rng):
    worst = 0.0
    for w in rotation_vectors(rng):
        ref = pin.Jlog3(pin.exp3(w))
        worst = max(worst, fro(jlog3(w) - ref) / fro(ref))
    # at w = 0 exactly
    assert np.allclose(jlog3(np.zeros(3)), np.eye(3), rtol=0, atol=1e-15)
    print(f"\njlog3 vs pinocchio.Jlog3(exp3(w)): worst relative error {worst:.2e}")
    assert worst < 1e-9


def _jlog3_long_double(w: np.ndarray) -> np.ndarray:
    """I + [w]/2 + c(t) [w]^2 in 80-bit long double, c(t) = 1/t^2 - cot(t/2) / (2t)."""
    w = w.astype(np.longdouble)
    t = np.sqrt(w @ w)
    W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]], dtype=np.longdouble)
    if t < 1e-3:
        c = np.longdouble(1) / 12 + t * t / 720 + t ** 4 / 30240
    else:
        c = 1 / t ** 2 - 1 / np.tan(t / 2) / (2 * t)
    return (np.eye(3, dtype=np.longdouble) + W / 2 + c * (W @ W)).astype(float)


@pytest.mark.skipif(np.finfo(np.longdouble).eps > 1e-18, reason="long double is not 80-bit here")
def test_jlog3_matches_extended_precision(rng):
    """Tighter than the Pinocchio comparison: Pinocchio's own Jlog3 loses ~3e-10 near
    |w| = 5e-4 (cancellation in 1/t^2 - cot(t/2)/(2t)); redteleop's must not."""
    worst = 0.0
    for w in rotation_vectors(rng):
        ref = _jlog3_long_double(w)
        worst = max(worst, fro(jlog3(w) - ref) / fro(ref))
    print(f"\njlog3 vs long-double formula: worst relative error {worst:.2e}")
    assert worst < 1e-14


def test_jlog3_dot_matches_finite_differences(rng):
    worst = 0.0
    for w in rotation_vectors(rng):
        w_dot = rng.standard_normal(3)
        fd = (jlog3(w + FD_STEP * w_dot) - jlog3(w - FD_STEP * w_dot)) / (2 * FD_STEP)
        worst = max(worst, rel_err(jlog3_dot(w, w_dot), fd))
    print(f"\njlog3_dot vs central differences: worst relative error {worst:.2e}")
    assert worst < TOL_FD


def test_jlog3_dot_at_zero():
    w_dot = np.array([0.3, -0.2, 0.5])
    expected = 0.5 * np.array([[0, -w_dot[2], w_dot[1]], [w_dot[2], 0, -w_dot[0]],
                               [-w_dot[1], w_dot[0], 0]])
    assert np.allclose(jlog3_dot(np.zeros(3), w_dot), expected, rtol=0, atol=1e-15)


# -- projector -----------------------------------------------------------------------------

def _svd_min(a: np.ndarray) -> float:
    return float(np.linalg.svd(a, compute_uv=False)[-1])


def test_arm_projector_sigma_min_is_smallest_singular_value(tele, rng):
    worst = 0.0
    for _ in range(50):
        q = tele.random_configuration(rng, MARGIN)
        v = rng.standard_normal(tele.nv)
        for i, (data, s) in enumerate(zip(tele._data, tele.slices)):
            t = tele.arm_terms(i, data, q[s], v[s])
            out = arm_projector(t.M, t.C, t.J, t.J_dot)
            Jf, sigma = out[2], out[8]
            ref = _svd_min(Jf)
            assert np.allclose(Jf, t.J @ np.linalg.inv(t.M), rtol=1e-9, atol=1e-12 * fro(Jf))
            if ref >= SIGMA_SKIP:
                worst = max(worst, abs(sigma - ref) / ref)
        # and the snapshot's sigma_min is the smaller of the two arms'
        snap = tele.compute(q, v, check=False)
        ref = min(_svd_min(snap.Jf[ts, s]) for ts, s in zip(tele.task_slices, tele.slices))
        assert abs(snap.sigma_min - ref) <= 1e-9 * ref + 1e-7 * fro(snap.Jf)
    print(f"\n[{combo_id(tele)}] sigma_min vs numpy svd (sigma >= {SIGMA_SKIP}): "
          f"worst relative error {worst:.2e}")
    assert worst < 1e-9


def test_arm_projector_random_matrices():
    rng = np.random.default_rng(3)
    for n, m in ((7, 3), (7, 6), (6, 6), (6, 3)):
        for _ in range(20):
            B = rng.standard_normal((n, n))
            M = B @ B.T + n * np.eye(n)
            C = rng.standard_normal((n, n))
            J = rng.standard_normal((m, n))
            J_dot = rng.standard_normal((m, n))
            Minv, M_dot, Jf, Jf_dot, Jp, Jp_dot, P, J_phi, sigma = arm_projector(M, C, J, J_dot)
            assert np.allclose(Minv, np.linalg.inv(M), rtol=1e-10, atol=1e-14)
            assert np.allclose(M_dot, C + C.T)
            # eigvalsh(Jf Jf^T) loses about eps ||Jf||^2 / sigma: allow 1e-13 of that
            ref, norm2 = _svd_min(Jf), np.linalg.norm(Jf, 2)
            assert abs(sigma - ref) <= 1e-10 * ref + 1e-13 * norm2 ** 2 / ref
            assert np.allclose(Jp, np.linalg.pinv(Jf), rtol=1e-9, atol=1e-12)

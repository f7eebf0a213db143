"""Property test (hypothesis): the identities (21), (23)-(27) of the pseudo-inverse and the
null-space projector hold at random (q, v) away from singularities, and P projects onto a
null space of dimension n - 2m."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import redteleop

from tests.sim._fixtures import SETTINGS

TELES = {combo: redteleop.Teleoperator(combo[0], combo[1], task=combo[2])
         for combo in (("panda", "panda", "position"), ("panda", "xarm7", "pose"))}

MARGIN = 0.02
SIGMA_MIN = 1e-2      # skip draws this close to a singularity (the identities lose digits there)
TOL = 1e-9            # residual / max(1, kappa), kappa = ||J_f^+|| ||J_f||


@st.composite
def states(draw, tele):
    u = np.array(draw(st.lists(st.floats(0.0, 1.0), min_size=tele.nv, max_size=tele.nv)))
    lo = tele.lower + MARGIN * (tele.upper - tele.lower)
    hi = tele.upper - MARGIN * (tele.upper - tele.lower)
    v = np.array(draw(st.lists(st.floats(-3.0, 3.0), min_size=tele.nv, max_size=tele.nv)))
    return lo + u * (hi - lo), v


@pytest.mark.parametrize("combo", list(TELES), ids=["-".join(c) for c in TELES])
def test_projector_identities(combo):
    tele = TELES[combo]

    @settings(SETTINGS, max_examples=50)
    @given(states(tele))
    def check(state):
        q, v = state
        snap = tele.compute(q, v, check=False)
        assume(snap.sigma_min > SIGMA_MIN)
        Jf, Jp, P, Jphi = snap.Jf, snap.Jf_pinv, snap.P, snap.J_phi
        kappa = max(1.0, np.linalg.norm(Jf) * np.linalg.norm(Jp))
        # J_phi = d/dt(Jf+) Jf + Jf+ Jf_dot Jf+ Jf (28) can cancel to ~0 (e.g. one arm at
        # rest): measure the residual against the size of its terms, not of J_phi
        nrm = np.linalg.norm
        scale_phi = max(nrm(snap.Jf_pinv_dot) * nrm(Jf) + nrm(Jp) ** 2 * nrm(snap.Jf_dot) * nrm(Jf), 1e-300)
        residuals = {
            "(21) Jf Jf+ = I": np.linalg.norm(Jf @ Jp - np.eye(2 * tele.m)),
            "(23) P P = P": np.linalg.norm(P @ P - P),
            "(24) P^T = P": np.linalg.norm(P.T - P),
            "(25) Jf P = 0": np.linalg.norm(Jf @ P) / np.linalg.norm(Jf),
            "(26) P Jf+ = 0": np.linalg.norm(P @ Jp) / np.linalg.norm(Jp),
            "(27) P J_phi = J_phi": np.linalg.norm(P @ Jphi - Jphi) / scale_phi,
        }
        bad = {k: r / kappa for k, r in residuals.items() if not r / kappa < TOL}
        assert not bad, f"at q = {q.tolist()}, v = {v.tolist()}: {bad}"
        # the null space the identities describe is not empty (n > m) and P projects onto it
        assert np.isclose(np.trace(P), tele.nv - 2 * tele.m, atol=1e-8)

    check()

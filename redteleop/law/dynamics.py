"""M(q) and g(q) of one arm from the data of the one Pinocchio call the compiled step makes.

``pinocchio.computeCoriolisMatrix`` already runs the composite-rigid-body recursion for C:
its backward pass leaves, in ``data.Ag``, column block j = Ycrb_j S_j, the composite
inertia of joint j's subtree (world frame) applied to the joint's motion subspace, and in
``data.J`` the world-frame joint Jacobian, S_j. The rest of the joint-space model follows
from them without calling ``crba`` and ``computeGeneralizedGravity``:

- M_ij = S_i^T Ycrb_j S_j for i a support of j (the CRBA), 0 for joints on other
  branches; crba adds the rotor armature to the diagonal, so the same is done here;
- g_j = S_j^T Ycrb_j (-a_g), with a_g = (g, 0) the gravity field as a spatial
  acceleration: the subtree's weight as a wrench at the world origin, projected on the
  joint; since its angular part is 0, g_j = -g . Ag[0:3, j].

This is exact, not an approximation: both are the same sums Pinocchio forms, in another
order (the controller checks them against crba and computeGeneralizedGravity to 1e-9 at
construction; ``tests/backends/test_fast_path.py`` to rounding on every shipped arm). The numpy
backend keeps the three Pinocchio calls, so that its torques stay those of the released
law bit for bit.
"""

from __future__ import annotations

import numpy as np

from .jit import jitable


@jitable
def joint_space_into(M, g, J, Ag, ancestor, armature, gravity):
    """M (n x n) and g (n) of one arm in place, from its columns J, Ag (6 x n) of
    ``data.J`` and ``data.Ag`` after computeCoriolisMatrix; ``ancestor[i, j]`` is 1 where
    velocity i's joint supports velocity j's (the arm's kinematic tree), ``armature`` the
    rotor inertias, ``gravity`` the model's linear gravity (3)."""
    n = M.shape[0]
    for j in range(n):
        for i in range(j + 1):
            s = 0.0
            if ancestor[i, j] != 0.0:
                for k in range(6):
                    s += J[k, i] * Ag[k, j]
            M[i, j] = s
            M[j, i] = s
        M[j, j] += armature[j]
        g[j] = -(gravity[0] * Ag[0, j] + gravity[1] * Ag[1, j] + gravity[2] * Ag[2, j])


def ancestors(model) -> np.ndarray:
    """The ``ancestor`` matrix of :func:`joint_space_into` for a Pinocchio model: 1 at
    (i, j) where the joint of velocity i is the joint of velocity j or one of its
    supports."""
    out = np.zeros((model.nv, model.nv))
    for jid in range(1, model.njoints):
        cols = slice(model.joints[jid].idx_v, model.joints[jid].idx_v + model.joints[jid].nv)
        for sid in model.supports[jid]:
            if sid > 0:
                out[model.joints[sid].idx_v:model.joints[sid].idx_v + model.joints[sid].nv, cols] = 1.0
    return out

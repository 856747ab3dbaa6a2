"""Closed-form kinematics of the monopod leg, written once for numpy and jax.numpy.

Every function takes the array namespace ``xp`` (``numpy`` or ``jax.numpy``) so that the MJX
episode and the MuJoCo C reference episode run the very same planner and controller code.
The constants are read from the compiled MJCF (``LegGeometry.from_model``), never retyped.
The frame convention is the reference's: world-aligned, the base does not rotate.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class LegGeometry(NamedTuple):
    """Joint offsets and link inertial data of the leg, in each parent frame."""

    hfe_offset: np.ndarray  # HFE origin in the hip frame (after HAA)
    kfe_offset: np.ndarray  # KFE origin in the upper-leg frame
    foot_offset: np.ndarray  # foot origin in the lower-leg frame
    link_mass: np.ndarray  # (4,) hip assembly, upper leg, lower leg, foot
    link_com: np.ndarray  # (4, 3) CoM of each link in its own frame
    base_mass: float  # trunk (rigid with the base)
    fake_mass: np.ndarray  # (2,) the x and y slider links
    total_mass: float

    @property
    def thigh(self) -> float:
        return float(-self.kfe_offset[2])

    @property
    def shank(self) -> float:
        return float(-self.foot_offset[2])

    @property
    def lateral(self) -> float:
        """Total y offset of the foot in the hip frame (the HAA lever arm)."""
        return float(self.hfe_offset[1] + self.kfe_offset[1] + self.foot_offset[1])

    @staticmethod
    def from_model(model) -> "LegGeometry":
        """Reads the geometry from a compiled ``mujoco.MjModel`` of ``monopod.xml``."""
        bid = lambda name: model.body(name).id
        legs = [bid(n) for n in ("lf_hip_assembly", "lf_upper_leg", "lf_lower_leg", "lf_foot")]
        if np.any(model.body_pos[legs[0]] != 0):
            raise ValueError("the HAA joint must sit at the base origin")
        fakes = [bid("fake_link1"), bid("fake_link2")]
        return LegGeometry(
            hfe_offset=model.body_pos[legs[1]].copy(),
            kfe_offset=model.body_pos[legs[2]].copy(),
            foot_offset=model.body_pos[legs[3]].copy(),
            link_mass=model.body_mass[legs].copy(),
            link_com=model.body_ipos[legs].copy(),
            base_mass=float(model.body_mass[bid("base_link")]),
            fake_mass=model.body_mass[fakes].copy(),
            total_mass=float(model.body_subtreemass[fakes[0]]),
        )


def _cross(xp, a, b):
    """a x b for 3-vectors (numpy's cross is slow on single vectors)."""
    return xp.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _rot_x(xp, a):
    c, s = xp.cos(a), xp.sin(a)
    one, zero = xp.ones_like(a), xp.zeros_like(a)
    return xp.stack([xp.stack([one, zero, zero]), xp.stack([zero, c, -s]), xp.stack([zero, s, c])])


def _rot_y(xp, a):
    c, s = xp.cos(a), xp.sin(a)
    one, zero = xp.ones_like(a), xp.zeros_like(a)
    return xp.stack([xp.stack([c, zero, s]), xp.stack([zero, one, zero]), xp.stack([-s, zero, c])])


def _link_frames(xp, geo: LegGeometry, q):
    """Origins and rotations (base frame) of hip, upper leg, lower leg and foot."""
    r_hip = _rot_x(xp, q[0])
    r_upper = r_hip @ _rot_y(xp, q[1])
    r_lower = r_upper @ _rot_y(xp, q[2])
    p_hip = xp.zeros(3, dtype=q.dtype)
    p_upper = r_hip @ geo.hfe_offset
    p_lower = p_upper + r_upper @ geo.kfe_offset
    p_foot = p_lower + r_lower @ geo.foot_offset
    return (p_hip, p_upper, p_lower, p_foot), (r_hip, r_upper, r_lower, r_lower)


def foot_position(xp, geo: LegGeometry, q):
    """Foot origin relative to the base, for leg joints q = (haa, hfe, kfe)."""
    return _link_frames(xp, geo, q)[0][3]


def foot_jacobian(xp, geo: LegGeometry, q):
    """3x3 world-aligned Jacobian of the foot position with respect to the leg joints."""
    (_, p_upper, p_lower, p_foot), (r_hip, _, _, _) = _link_frames(xp, geo, q)
    x_axis = xp.asarray([1.0, 0.0, 0.0], dtype=q.dtype)
    y_axis = r_hip @ xp.asarray([0.0, 1.0, 0.0], dtype=q.dtype)
    cols = [_cross(xp, x_axis, p_foot), _cross(xp, y_axis, p_foot - p_upper), _cross(xp, y_axis, p_foot - p_lower)]
    return xp.stack(cols, axis=1)


def com_offset_and_jacobian(xp, geo: LegGeometry, q):
    """Mass-weighted leg CoM relative to the base (over the total mass) and its Jacobian.

    The trunk sits at the base origin, so it adds nothing here; ``com`` adds the base motion.
    """
    origins, rots = _link_frames(xp, geo, q)
    x_axis = xp.asarray([1.0, 0.0, 0.0], dtype=q.dtype)
    y_axis = rots[0] @ xp.asarray([0.0, 1.0, 0.0], dtype=q.dtype)
    zero = xp.zeros(3, dtype=q.dtype)
    offset = xp.zeros(3, dtype=q.dtype)
    jac = xp.zeros((3, 3), dtype=q.dtype)
    for i in range(4):
        c = origins[i] + rots[i] @ geo.link_com[i]
        cols = [
            _cross(xp, x_axis, c),
            _cross(xp, y_axis, c - origins[1]) if i >= 1 else zero,
            _cross(xp, y_axis, c - origins[2]) if i >= 2 else zero,
        ]
        w = geo.link_mass[i] / geo.total_mass
        offset = offset + w * c
        jac = jac + w * xp.stack(cols, axis=1)
    return offset, jac


def com(xp, geo: LegGeometry, qpos, qvel):
    """Whole-robot CoM position and velocity (world) from qpos/qvel = (x, y, z, haa, hfe, kfe)."""
    base, q_leg = qpos[:3], qpos[3:]
    offset, jac = com_offset_and_jacobian(xp, geo, q_leg)
    m_fake1, m_fake2 = geo.fake_mass
    mover = (geo.total_mass - m_fake1 - m_fake2) / geo.total_mass
    # the x slider sits at (x, 0, 0) and the y slider at (x, y, 0)
    fake = (m_fake1 * xp.stack([base[0], 0 * base[1], 0 * base[2]])
            + m_fake2 * xp.stack([base[0], base[1], 0 * base[2]])) / geo.total_mass
    fake_vel = (m_fake1 * xp.stack([qvel[0], 0 * qvel[1], 0 * qvel[2]])
                + m_fake2 * xp.stack([qvel[0], qvel[1], 0 * qvel[2]])) / geo.total_mass
    position = mover * base + fake + offset
    velocity = mover * qvel[:3] + fake_vel + jac @ qvel[3:]
    return position, velocity


class IKResult(NamedTuple):
    q: object  # leg joint angles
    clipped: object  # True where the point lay outside the workspace and was projected onto it


def inverse_kinematics(xp, geo: LegGeometry, p):
    """Closed-form IK: leg joints that put the foot at p (base frame), knee-backward branch.

    This is the branch of the reference's numeric IK warm-started at q0 (KFE < 0). Points outside
    the workspace are projected onto its boundary (straight leg, or the HAA lever-arm cylinder)
    and flagged, so the result is always finite.
    """
    lat, l1, l2 = geo.lateral, geo.thigh, geo.shank
    ryz2 = p[1] ** 2 + p[2] ** 2
    too_close = ryz2 < lat**2
    z_hip = -xp.sqrt(xp.maximum(ryz2 - lat**2, 0.0))
    q_haa = xp.arctan2(p[2], p[1]) - xp.arctan2(z_hip, lat)
    x_hip = p[0]
    reach2 = x_hip**2 + z_hip**2
    cos_knee = (reach2 - l1**2 - l2**2) / (2 * l1 * l2)
    too_far = cos_knee > 1.0
    q_kfe = -xp.arccos(xp.clip(cos_knee, -1.0, 1.0))
    foot_angle = xp.arctan2(-x_hip, -z_hip)
    q_hfe = foot_angle - xp.arctan2(l2 * xp.sin(q_kfe), l1 + l2 * xp.cos(q_kfe))
    q_haa = (q_haa + np.pi) % (2 * np.pi) - np.pi
    return IKResult(xp.stack([q_haa, q_hfe, q_kfe]), too_close | too_far)


def numeric_inverse_kinematics(xp, geo: LegGeometry, p, q_init, iterations=200, damping=1e-7, tolerance=1e-6,
                               stop_early=False, active=True):
    """The reference's numeric IK (locosim ``invKinFoot``): damped least squares from ``q_init``.

    Full steps dq = (J^T J + damping I)^-1 J^T e, e = p - foot(q), stopping once ||J^T e|| <
    ``tolerance`` or after ``iterations`` steps; no line search and no angle wrapping. Where the
    target lies near the folded knee it overshoots onto far branches, as the reference does.
    Returns an ``IKResult`` whose ``clipped`` flags a solve that did not converge.

    A converged (or stuck) solve is frozen, so the iterations after it change nothing. The numpy
    loop always leaves then; under jax ``stop_early`` leaves too (a ``while_loop``: for one solve
    at a time, as in the MuJoCo C engine's compiled controller), otherwise all ``iterations`` run
    (a fused ``fori_loop``, unrolled on a GPU: for batches, where some solve always runs to the end).
    Under ``vmap`` with ``stop_early`` the loop runs until every solve of the batch is done.
    ``active`` False skips the solve (it starts done): q is ``q_init``, not flagged. A batched
    episode passes its thrust flag, so that jumps in flight cost a leaving loop nothing.
    """

    q_init = xp.asarray(q_init, dtype=p.dtype)
    skipped = ~xp.asarray(active, dtype=bool)
    if xp is not np and not stop_early and ik_kernel_backend():
        from jumpjax.robot import ik_kernel  # pallas is imported only where it runs

        q, done = ik_kernel.solve(geo, p, q_init, skipped, iterations, damping, tolerance)
    else:
        q, done = dls_solve(xp, geo, p, q_init, iterations, damping, tolerance, stop_early, skipped)
    e = p - foot_position(xp, geo, q)
    converged = done | (xp.sqrt(xp.sum((foot_jacobian(xp, geo, q).T @ e) ** 2)) < tolerance)
    return IKResult(q, ~converged)


def dls_solve(xp, geo: LegGeometry, p, q_init, iterations, damping, tolerance, stop_early=False, done=False):
    """(q, done) after up to ``iterations`` ``dls_step``s from ``q_init`` (a solve that starts
    ``done`` stays there), as a numpy or XLA loop."""
    def body(_, carry):
        q, done = carry
        q, done = dls_step(xp, geo, p, (q[0], q[1], q[2]), done, damping, tolerance)
        return xp.stack(q), done

    return _fori_loop(xp, iterations, body, (q_init, xp.asarray(done, dtype=bool)), stop_early)


def dls_step(xp, geo: LegGeometry, p, q, done, damping, tolerance):
    """One step of the numeric IK on ``q = (haa, hfe, kfe)``, scalars or arrays of one shape:
    ``done`` once ||J^T e|| < ``tolerance``; a done or non-finite step leaves q unchanged.
    Returns (q, done or stuck). Written element-wise, so that the XLA loop and the GPU kernel
    (``ik_kernel``) run the same arithmetic."""
    foot, jac = _foot_and_jacobian_scalar(xp, geo, q)
    e = [p[i] - foot[i] for i in range(3)]
    grad = [sum(jac[i][j] * e[i] for i in range(3)) for j in range(3)]  # J^T e
    done = done | (xp.sqrt(grad[0] ** 2 + grad[1] ** 2 + grad[2] ** 2) < tolerance)
    jtj = [[sum(jac[k][i] * jac[k][j] for k in range(3)) + (damping if i == j else 0.0) for j in range(3)]
           for i in range(3)]
    step = _solve3_scalar(xp, jtj, grad)
    finite = (xp.abs(step[0]) < np.inf) & (xp.abs(step[1]) < np.inf) & (xp.abs(step[2]) < np.inf)  # isfinite
    keep = done | ~finite
    return tuple(xp.where(keep, q[i], q[i] + step[i]) for i in range(3)), keep


def _foot_and_jacobian_scalar(xp, geo: LegGeometry, q):
    """Foot position and its 3x3 Jacobian as nested lists of element-wise expressions.

    The same quantities as ``foot_position`` and ``foot_jacobian``, written without matrix
    products so that XLA fuses a whole IK iteration into one kernel (the numeric IK runs 200
    of them per 1 ms step). p = Rx(haa) v, v = hfe + Ry(hfe) kfe + Ry(hfe + kfe) foot.
    """
    a, b, c = geo.hfe_offset, geo.kfe_offset, geo.foot_offset
    s0, c0 = xp.sin(q[0]), xp.cos(q[0])
    s1, c1 = xp.sin(q[1]), xp.cos(q[1])
    s12, c12 = xp.sin(q[1] + q[2]), xp.cos(q[1] + q[2])
    ry = lambda cs, sn, w: (cs * w[0] + sn * w[2], w[1], -sn * w[0] + cs * w[2])
    dry = lambda cs, sn, w: (-sn * w[0] + cs * w[2], 0.0, -cs * w[0] - sn * w[2])
    k, f = ry(c1, s1, b), ry(c12, s12, c)
    v = [a[i] + k[i] + f[i] for i in range(3)]
    rx = lambda w: (w[0], c0 * w[1] - s0 * w[2], s0 * w[1] + c0 * w[2])
    foot = rx(v)
    dk, df = dry(c1, s1, b), dry(c12, s12, c)
    d_hfe = rx([dk[i] + df[i] for i in range(3)])
    d_kfe = rx(df)
    d_haa = (0.0 * foot[0], -foot[2], foot[1])  # x axis cross p
    jac = [[d_haa[i], d_hfe[i], d_kfe[i]] for i in range(3)]
    return foot, jac


def _solve3_scalar(xp, a, b):
    """Cramer's rule on a 3x3 system given as nested lists (element-wise, fusible)."""
    def det(m):
        return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))
    d = det(a)
    cols = [[[b[i] if j == col else a[i][j] for j in range(3)] for i in range(3)] for col in range(3)]
    return [det(m) / d for m in cols]


# Unrolled copies of the fused IK iteration per loop trip, by backend: on a GPU they save kernel
# launches; on the CPU they save nothing at run time and lengthen the XLA compile of every program
# with the numeric IK (BENCHMARKS.md "Start-up"), so the loop stays rolled there.
IK_UNROLL = {"gpu": 20, "cuda": 20, "rocm": 20}
# How a backend runs a batch of numeric IK solves (``ik_kernel``), instead of one vectorised XLA
# loop over the batch ("xla"): "triton", one fused GPU kernel (every step of a solve in registers);
# "interpret", that kernel's program through the Pallas interpreter (how the CPU tests check it);
# "compact", the CPU's: a short loop for all, then the few solves still running, 16 at a time.
# $JUMPJAX_IK_KERNEL overrides it, e.g. to time one against another.
IK_KERNEL = {"gpu": "triton", "cuda": "triton", "cpu": "compact"}
IK_KERNEL_MODES = ("xla", "triton", "interpret", "compact")


def batched_ik_leaves_early() -> bool:
    """Whether a batched engine's numeric IK runs as a loop that leaves once every solve of the
    batch is done (``stop_early``): on the CPU, where the loop's steps cost arithmetic, not
    kernel launches, and only where it runs the XLA loop. The angles are the same either way."""
    import jax

    return jax.default_backend() == "cpu" and ik_kernel_backend() is None


def ik_kernel_backend() -> str | None:
    """How this process runs a batch of numeric IK solves: "triton", "interpret", "compact" or None
    (the XLA loop). One device only: a Pallas call is not partitioned over a sharded batch."""
    import os

    import jax

    mode = os.environ.get("JUMPJAX_IK_KERNEL") or IK_KERNEL.get(jax.default_backend(), "xla")
    if mode not in IK_KERNEL_MODES:
        raise ValueError(f"JUMPJAX_IK_KERNEL must be one of {IK_KERNEL_MODES}, got {mode!r}")
    return None if mode == "xla" or jax.device_count() > 1 else mode


def _fori_loop(xp, n, body, carry, stop_early=False):
    """``n`` steps of ``body`` on ``carry = (value, done)``, leaving once ``done`` where the backend
    allows it: a plain loop under numpy; under jax a ``while_loop`` (``stop_early``) or a
    ``fori_loop`` (``body`` must then leave a done carry unchanged; the results are the same)."""
    if xp is np:
        for i in range(n):
            carry = body(i, carry)
            if bool(carry[1]):
                break
        return carry
    import jax

    if stop_early:
        def step(state):
            i, inner = state
            return i + 1, body(i, inner)

        return jax.lax.while_loop(lambda state: (state[0] < n) & ~state[1][1], step, (0, carry))[1]
    return jax.lax.fori_loop(0, n, body, carry, unroll=IK_UNROLL.get(jax.default_backend(), 1))


def damped_pinv_apply(xp, jac, v, damping=1e-6):
    """J^T (J J^T + damping I)^-1 v: the pseudo-inverse, finite at the straight-leg singularity."""
    jjt = jac @ jac.T + damping * xp.eye(3, dtype=jac.dtype)
    return jac.T @ xp.linalg.solve(jjt, v)

"""Titan II forward kinematics, analytic Jacobian and closed-form inverse kinematics.

Structure: waist yaw about base z; shoulder, elbow and wrist pitch about parallel horizontal axes
normal to the arm plane; wrist yaw about the axis that lies in the arm plane and is normal to the
wrist link; wrist rotate about the tool approach axis. The wrist yaw and rotate axes cross at the
wrist-yaw centre; the tool point lies ``tool_length`` beyond it on the approach axis. Joint and
base-frame conventions are in ``titan_driver.arm.geometry``.

Tool frame (``Pose.rotation`` columns): z = approach axis (base +x at q = 0); x = the wrist yaw
axis when wrist_rotate = 0 (base +z at q = 0: "up" in the arm plane, normal to the wrist link),
turned by wrist_rotate about z; y = z cross x (base -y at q = 0). At ``READY_Q`` the tool frame is
x = base +x, y = base -y, z = base -z (RPY = (pi, 0, 0)).

Singularities (exact: |det J| = rho * upper_arm * forearm * |sin(elbow)| * |cos(wrist_yaw)|, rho
the wrist-yaw centre's distance from the waist axis):

- the wrist-yaw centre on the waist axis (rho = 0): the waist angle is undefined;
- the arm fully stretched (elbow = 0; folded at 180 deg is outside the elbow limits);
- wrist yaw at +-90 deg: the approach axis is normal to the arm plane and parallel to the pitch
  axes, so wrist pitch and wrist rotate turn the tool about the same axis.

``singularity_measures`` gives the three as dimensionless numbers (0 = singular, 1 = far):
rho / reach, |sin(elbow)|, |cos(wrist_yaw)|.

Solvability (inverse kinematics): given the tool pose, the wrist-yaw centre is fixed
(``c = p - tool_length * a``); its azimuth fixes the waist angle and so the arm plane (two
branches: facing c, or facing away with the shoulder leaning back). The wrist yaw axis lies in that
plane, so the approach axis splits uniquely into an in-plane direction u (set by the pitch sum)
and an out-of-plane part: ``a = cos(wrist_yaw) u + sin(wrist_yaw) y_plane``. With |wrist_yaw| <= 90
deg every approach direction except exactly +-y_plane is met, and wrist rotate then sets the roll.
So the structure restricts no orientation by itself: a pose is reachable exactly iff the wrist
pitch point ``c - wrist_link * u`` lies within upper_arm + forearm of the shoulder axis and every
joint of one of the (up to four: waist facing/away x elbow up/down) solutions is within its limits.
An orientation that cannot be met within the limits is not approximated: ``inverse`` raises
KinematicsError naming the joint, its needed angle and its limit. Callers that want a best effort
(teleoperation) should limit the command in Cartesian space or move along the Jacobian instead.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from titan_driver.arm.geometry import READY_Q, ArmGeometry, JointLimits, as_joint_vector
from titan_driver.arm.pose import Pose
from titan_driver.errors import KinematicsError

SINGULARITY_NAMES: tuple[str, ...] = (
    "wrist-yaw centre on the waist axis (waist angle undefined)",
    "arm fully stretched (elbow straight)",
    "wrist yaw at +-90 deg (approach axis normal to the arm plane; wrist pitch and rotate aligned)",
)
"""Descriptions of the three singularities, in ``singularity_measures`` order."""

JOINT_AXIS_ROWS: tuple[int, ...] = (1, 2, 3, 4, 5, 5)
"""For joint i, the row of ``joint_origins`` that lies on its axis."""

_TWO_PI = 2.0 * math.pi
_READY: list[float] = READY_Q.tolist()
_PACK6 = struct.Struct("=6d").pack  # native order: the bytes of a float64 array of the same six numbers
_FLOAT64 = np.dtype(np.float64)
_PACK36 = struct.Struct("=36d").pack


def matrix_6x6(*values: float) -> np.ndarray:
    """A new (6, 6) float64 array of 36 floats in row order (the per-cycle Jacobian and mass matrix).

    Packed into bytes and copied into an array of its own: about half the cost of ``np.array`` of a list of 36,
    which first inspects every item for its type and the list for its shape. The same numbers, bit for bit.
    """
    return np.frombuffer(_PACK36(*values)).copy().reshape(6, 6)


def _wrap(angle: float) -> float:
    """``angle`` wrapped into (-pi, pi]."""
    a = math.fmod(angle + math.pi, _TWO_PI)
    if a <= 0.0:
        a += _TWO_PI
    return a - math.pi


class TitanKinematics:
    """Forward, differential and inverse kinematics of the Titan II at its tool point."""

    def __init__(self, geometry: ArmGeometry | None = None, limits: JointLimits | None = None) -> None:
        self.geometry = geometry if geometry is not None else ArmGeometry()
        self.limits = limits if limits is not None else JointLimits()
        g = self.geometry
        self._h = g.base_height
        self._l0 = g.shoulder_offset
        self._l1 = g.upper_arm
        self._l2 = g.forearm
        self._l3 = g.wrist_link
        self._l4 = g.tool_length
        self._reach = g.reach
        self._last_chain: tuple[bytes, tuple[float, ...]] | None = None

    # -- joint vector handling ------------------------------------------------------------------

    @staticmethod
    def _angles(q: object) -> list[float]:
        """``q`` as 6 Python floats (fast path for a float array of shape (6,))."""
        if isinstance(q, np.ndarray) and q.shape == (6,):
            vals = q.tolist()
            if all(map(math.isfinite, vals)):
                return vals
        return as_joint_vector(q).tolist()

    def _chain(self, q: object) -> tuple[float, ...]:
        """Trig terms and arm-plane coordinates shared by forward, jacobian and joint_origins."""
        if type(q) is np.ndarray and q.dtype is _FLOAT64 and q.shape == (6,):
            # a float64 array's own bytes are the cache key: the second evaluation in a cycle (the dynamics
            # model's) is found without converting and checking the angles again (they were, for the first)
            key = q.tobytes()
            last = self._last_chain
            if last is not None and last[0] == key:
                return last[1]
            return self._chain_of(self._angles(q), key)
        return self._chain_of(self._angles(q))

    def _chain_of(self, angles: list[float], key: bytes | None = None) -> tuple[float, ...]:
        # The cycle evaluates the chain of the same q twice (kinematics, then the dynamics model): the last one
        # is kept, keyed by the angles' bytes (bit for bit: 0.0 == -0.0, but their sines differ). ``key``: those
        # bytes, when the caller has them.
        if key is None:
            key = _PACK6(*angles)
        last = self._last_chain
        if last is not None and last[0] == key:
            return last[1]
        q1, q2, q3, q4, q5, q6 = angles
        c1, s1 = math.cos(q1), math.sin(q1)
        p23 = q2 + q3
        p234 = p23 + q4
        c2, s2 = math.cos(q2), math.sin(q2)
        c23, s23 = math.cos(p23), math.sin(p23)
        c234, s234 = math.cos(p234), math.sin(p234)
        c5, s5 = math.cos(q5), math.sin(q5)
        c6, s6 = math.cos(q6), math.sin(q6)
        # Arm-plane coordinates: r along the horizontal radial direction, z up; y normal to the plane.
        r2, z2 = self._l0, self._h
        r3, z3 = r2 + self._l1 * c2, z2 + self._l1 * s2
        r4, z4 = r3 + self._l2 * c23, z3 + self._l2 * s23
        r5, z5 = r4 + self._l3 * c234, z4 + self._l3 * s234
        l4c5 = self._l4 * c5
        r6, y6, z6 = r5 + l4c5 * c234, self._l4 * s5, z5 + l4c5 * s234
        chain = (c1, s1, c234, s234, c5, s5, c6, s6, r2, z2, r3, z3, r4, z4, r5, z5, r6, y6, z6)
        self._last_chain = (key, chain)
        return chain

    # -- forward --------------------------------------------------------------------------------

    def forward(self, q: object) -> Pose:
        """Tool pose (tool point, base<-tool rotation) at joint angles ``q`` (rad)."""
        c1, s1, c234, s234, c5, s5, c6, s6, *_, r6, y6, z6 = self._chain(q)
        return Pose(
            np.array([c1 * r6 - s1 * y6, s1 * r6 + c1 * y6, z6]),
            self._rotation(c1, s1, c234, s234, c5, s5, c6, s6),
        )

    @staticmethod
    def _rotation(
        c1: float, s1: float, c234: float, s234: float, c5: float, s5: float, c6: float, s6: float
    ) -> np.ndarray:
        # Tool axes in arm-plane coordinates (r, y, z), then turned by the waist into the base frame.
        s6s5, c6s5 = s6 * s5, c6 * s5
        xr, xy, xz = -c6 * s234 + s6s5 * c234, -s6 * c5, c6 * c234 + s6s5 * s234
        yr, yy, yz = s6 * s234 + c6s5 * c234, -c6 * c5, -s6 * c234 + c6s5 * s234
        zr, zy, zz = c5 * c234, s5, c5 * s234
        return np.array(  # from a flat list, reshaped: cheaper than from nested lists (the per-cycle call)
            [
                *(c1 * xr - s1 * xy, c1 * yr - s1 * yy, c1 * zr - s1 * zy),
                *(s1 * xr + c1 * xy, s1 * yr + c1 * yy, s1 * zr + c1 * zy),
                *(xz, yz, zz),
            ]
        ).reshape(3, 3)

    def joint_origins(self, q: object) -> np.ndarray:
        """(7, 3) points in the base frame, for drawing and for link mid-points.

        Rows: 0 base origin; 1 waist axis at shoulder height; 2 shoulder axis; 3 elbow axis;
        4 wrist pitch axis; 5 wrist-yaw centre (on both the wrist yaw and wrist rotate axes);
        6 tool point. ``JOINT_AXIS_ROWS[i]`` is the row on joint i's axis.
        """
        c1, s1, _, _, _, _, _, _, r2, z2, r3, z3, r4, z4, r5, z5, r6, y6, z6 = self._chain(q)
        return np.array(
            [
                [0.0, 0.0, 0.0],
                [0.0, 0.0, z2],
                [c1 * r2, s1 * r2, z2],
                [c1 * r3, s1 * r3, z3],
                [c1 * r4, s1 * r4, z4],
                [c1 * r5, s1 * r5, z5],
                [c1 * r6 - s1 * y6, s1 * r6 + c1 * y6, z6],
            ]
        )

    def joint_axes(self, q: object) -> np.ndarray:
        """(6, 3) unit vectors of the joint axes in the base frame (positive rotation right-handed)."""
        c1, s1, c234, s234, c5, s5, *_ = self._chain(q)
        nr, nz = -s234, c234
        ar, ay, az = c5 * c234, s5, c5 * s234
        return np.array(
            [
                [0.0, 0.0, 1.0],
                [s1, -c1, 0.0],
                [s1, -c1, 0.0],
                [s1, -c1, 0.0],
                [c1 * nr, s1 * nr, nz],
                [c1 * ar - s1 * ay, s1 * ar + c1 * ay, az],
            ]
        )

    # -- Jacobian -------------------------------------------------------------------------------

    def jacobian(self, q: object) -> np.ndarray:
        """(6, 6) geometric Jacobian at the tool point, base frame, rows [v; w].

        Column i is [z_i x (p - p_i); z_i] for the revolute joint i; v is the tool point's velocity.
        """
        return self._jacobian(self._chain(q))

    def forward_jacobian(self, q: object) -> tuple[Pose, np.ndarray]:
        """``(forward(q), jacobian(q))`` sharing one evaluation of the chain (the per-cycle call)."""
        ch = self._chain(q)
        c1, s1, c234, s234, c5, s5, c6, s6, *_, r6, y6, z6 = ch
        pose = Pose(
            np.array([c1 * r6 - s1 * y6, s1 * r6 + c1 * y6, z6]),
            self._rotation(c1, s1, c234, s234, c5, s5, c6, s6),
        )
        return pose, self._jacobian(ch)

    def _jacobian(self, ch: tuple[float, ...]) -> np.ndarray:
        c1, s1, c234, s234, c5, s5, _, _, r2, z2, r3, z3, r4, z4, _, _, r6, y6, z6 = ch
        l4 = self._l4
        # Linear parts in arm-plane coordinates (r, y, z). Pitch joint about -y at (r_i, z_i):
        # (-y) x (dr r + dy y + dz z) = -dz r + dr z.
        v5r, v5y, v5z = -l4 * s5 * c234, l4 * c5, -l4 * s5 * s234
        nr, nz = -s234, c234
        ar, ay, az = c5 * c234, s5, c5 * s234
        # Base frame: (vr, vy, vz) -> (c1 vr - s1 vy, s1 vr + c1 vy, vz); rows of six.
        return matrix_6x6(
            *(-c1 * y6 - s1 * r6, -c1 * (z6 - z2), -c1 * (z6 - z3), -c1 * (z6 - z4), c1 * v5r - s1 * v5y, 0.0),
            *(-s1 * y6 + c1 * r6, -s1 * (z6 - z2), -s1 * (z6 - z3), -s1 * (z6 - z4), s1 * v5r + c1 * v5y, 0.0),
            *(0.0, r6 - r2, r6 - r3, r6 - r4, v5z, 0.0),
            *(0.0, s1, s1, s1, c1 * nr, c1 * ar - s1 * ay),
            *(0.0, -c1, -c1, -c1, s1 * nr, s1 * ar + c1 * ay),
            *(1.0, 0.0, 0.0, 0.0, nz, az),
        )

    # -- singularities --------------------------------------------------------------------------

    def singularity_measures(self, q: object) -> np.ndarray:
        """[rho / reach, |sin(elbow)|, |cos(wrist_yaw)|]: 0 at each singularity, up to 1 far from it."""
        qs = self._angles(q)
        ch = self._chain_of(qs)
        return np.array([abs(ch[14]) / self._reach, abs(math.sin(qs[2])), abs(ch[4])])

    def manipulability(self, q: object) -> float:
        """Yoshikawa's measure sqrt(det(J J^T)) = |det J| (m^3), in closed form."""
        qs = self._angles(q)
        ch = self._chain_of(qs)
        return abs(ch[14]) * self._l1 * self._l2 * abs(math.sin(qs[2])) * abs(ch[4])

    def near_singularity(self, q: object, threshold: float = 0.05) -> str | None:
        """The description of the nearest singularity whose measure is below ``threshold``, else None.

        Truthy when near a singularity, so ``if kin.near_singularity(q): ...`` reads naturally.
        """
        m = self.singularity_measures(q).tolist()
        i = min(range(3), key=m.__getitem__)
        if m[i] < threshold:
            return f"{SINGULARITY_NAMES[i]}: measure {m[i]:.3g} < {threshold:.3g}"
        return None

    # -- inverse --------------------------------------------------------------------------------

    def inverse(self, pose: Pose, q_seed: object = None, *, singularity_threshold: float = 1e-3) -> np.ndarray:
        """Joint angles (rad) that put the tool at ``pose``, the solution nearest ``q_seed``.

        Closed form: wrist-yaw centre, waist from its azimuth (facing it or facing away), wrist yaw
        and the pitch sum from the approach axis, elbow up/down for the planar shoulder-elbow pair,
        wrist rotate from the tool x axis. Of the solutions within the joint limits the one nearest
        ``q_seed`` (default ``READY_Q``) is returned. Raises KinematicsError when the pose is out of
        reach, needs a joint beyond its limit, or is within ``singularity_threshold`` (the
        dimensionless measures of ``singularity_measures``) of a singularity.
        """
        seed = _READY if q_seed is None else self._angles(q_seed)
        valid = self._solutions(pose, singularity_threshold)
        # Pure Python on lists (the per-cycle call): numpy costs more than it saves on 6 numbers. The first
        # nearest wins, as with min(); the squared distance is summed left to right, as sum() does.
        s0, s1, s2, s3, s4, s5 = seed
        best, best_d = None, 0.0
        for q in valid:
            a0, a1, a2, a3, a4, a5 = q
            d = (
                0
                + (a0 - s0) * (a0 - s0)
                + (a1 - s1) * (a1 - s1)
                + (a2 - s2) * (a2 - s2)
                + (a3 - s3) * (a3 - s3)
                + (a4 - s4) * (a4 - s4)
                + (a5 - s5) * (a5 - s5)
            )
            if best is None or d < best_d:
                best, best_d = q, d
        return np.array(best)

    def inverse_solutions(self, pose: Pose, *, singularity_threshold: float = 1e-3) -> list[np.ndarray]:
        """Every solution within the joint limits (at most 4: waist facing/away x elbow up/down).

        Never empty: raises KinematicsError as ``inverse`` does when no solution is within limits.
        """
        return [np.array(q) for q in self._solutions(pose, singularity_threshold)]

    def _solutions(self, pose: Pose, singularity_threshold: float, prune: bool = True) -> list[list[float]]:
        """``inverse_solutions`` as lists of floats, clipped into the limits.

        ``prune``: skip a waist branch whose waist angle is beyond its limit (none of its solutions can be
        valid: half the work of the per-cycle call when the other branch faces away). The valid solutions are
        the same; only when there is none is the search repeated unpruned, for the full error message.
        """
        lim = self.limits
        lo, hi = lim.lower.tolist(), lim.upper.tolist()
        tol = 1e-9
        (px, py, pz), ((xx, _, ax), (xy, _, ay), (xz, _, az)) = pose.validated()
        h, l0, l1, l2, l3, l4 = self._h, self._l0, self._l1, self._l2, self._l3, self._l4

        cx, cy, cz = px - l4 * ax, py - l4 * ay, pz - l4 * az  # wrist-yaw centre
        rho = math.hypot(cx, cy)
        if rho < singularity_threshold * self._reach:
            raise KinematicsError(
                f"pose is near a singularity: the wrist-yaw centre is {rho:.4f} m from the waist axis "
                f"(waist angle undefined; keep it at least {singularity_threshold * self._reach:.4f} m away)"
            )
        # |cos(wrist_yaw)| is the approach axis's in-plane part: the same for both waist branches.
        c5 = math.sqrt(max(0.0, 1.0 - ((-cy * ax + cx * ay) / rho) ** 2))
        if c5 < singularity_threshold:
            s5 = max(-1.0, min(1.0, (-cy * ax + cx * ay) / rho))
            raise KinematicsError(
                f"pose is near a singularity: wrist yaw at {math.degrees(math.asin(s5)):+.2f} deg "
                f"(approach axis normal to the arm plane, so wrist pitch and wrist rotate are aligned)"
            )

        base = math.atan2(cy, cx)
        solutions: list[list[float]] = []
        reach_error: str | None = None
        for k, q1 in enumerate((base, _wrap(base + math.pi))):
            if prune and not lo[0] - tol <= q1 <= hi[0] + tol:
                continue
            c1, s1 = math.cos(q1), math.sin(q1)
            a_r, a_y = c1 * ax + s1 * ay, -s1 * ax + c1 * ay  # approach in arm-plane coordinates
            q5 = math.atan2(a_y, math.hypot(a_r, az))
            p234 = math.atan2(az, a_r)
            c234, s234 = math.cos(p234), math.sin(p234)
            cc5, ss5 = math.cos(q5), math.sin(q5)
            # Tool x axis against the wrist frame before roll: x0 = n, y0 = -c5 y + s5 u.
            x_r, x_y = c1 * xx + s1 * xy, -s1 * xx + c1 * xy
            along_n = -s234 * x_r + c234 * xz
            along_y0 = ss5 * (c234 * x_r + s234 * xz) - cc5 * x_y
            q6 = math.atan2(along_y0, along_n)
            # Wrist pitch point in the plane, relative to the shoulder axis.
            rc = c1 * cx + s1 * cy  # +rho facing the centre, -rho facing away
            xp = rc - l3 * c234 - l0
            zp = cz - l3 * s234 - h
            dist = math.hypot(xp, zp)
            c3 = (dist * dist - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
            if c3 > 1.0 + 1e-12 or c3 < -1.0 - 1e-12:
                if k == 0:
                    reach_error = self._reach_message(dist, px, py, pz, c3 > 1.0)
                continue
            c3 = max(-1.0, min(1.0, c3))
            s3 = math.sqrt(1.0 - c3 * c3)
            if s3 < singularity_threshold:
                if k == 0 and c3 > 0.0:
                    reach_error = (
                        f"pose is near a singularity: arm fully stretched (elbow at "
                        f"{math.degrees(math.atan2(s3, c3)):.3f} deg; the wrist pitch axis is {dist:.4f} m "
                        f"from the shoulder axis, upper_arm + forearm = {l1 + l2:.4f} m)"
                    )
                elif k == 0:
                    reach_error = (
                        f"pose needs elbow_pitch = +-{math.degrees(math.atan2(s3, c3)):.2f} deg (arm folded "
                        f"back on itself), beyond its limit [{math.degrees(self.limits.lower[2]):.1f}, "
                        f"{math.degrees(self.limits.upper[2]):.1f}] deg"
                    )
                continue
            for sign in (-1.0, 1.0):  # elbow up (negative elbow angle) first
                q3 = sign * math.atan2(s3, c3)
                q2 = math.atan2(zp, xp) - math.atan2(l2 * math.sin(q3), l1 + l2 * c3)
                q2 = _wrap(q2)
                q4 = _wrap(p234 - q2 - q3)
                solutions.append([q1, q2, q3, q4, q5, q6])

        valid = []
        for q in solutions:  # a plain loop: a generator per solution costs more than the test
            for v, lo_i, hi_i in zip(q, lo, hi, strict=True):
                if not lo_i - tol <= v <= hi_i + tol:
                    break
            else:
                # min(max(v, lo), hi) as the builtins decide it, without 12 builtin calls per solution
                for i, v in enumerate(q):
                    lo_i, hi_i = lo[i], hi[i]
                    v = lo_i if lo_i > v else v
                    q[i] = hi_i if hi_i < v else v
                valid.append(q)
        if valid:
            return valid
        if prune:
            return self._solutions(pose, singularity_threshold, prune=False)
        if reach_error is not None or not solutions:
            raise KinematicsError(reach_error or "pose out of reach on both waist branches")

        def excess(q: list[float]) -> float:
            return sum(max(lo_i - v, 0.0) + max(v - hi_i, 0.0) for v, lo_i, hi_i in zip(q, lo, hi, strict=True))

        best = min(solutions, key=excess)
        viol = lim.violations(np.array(best), tol)
        raise KinematicsError(
            f"pose needs {'; '.join(viol)} (the closest of {len(solutions)} inverse-kinematics solutions; "
            f"the others exceed their limits further)"
        )

    def _reach_message(self, dist: float, px: float, py: float, pz: float, too_far: bool) -> str:
        l1, l2 = self._l1, self._l2
        tool_dist = math.dist((px, py, pz), (0.0, 0.0, self._h))
        if too_far:
            bound = f"more than upper_arm + forearm = {l1 + l2:.3f} m"
        else:
            bound = f"less than |upper_arm - forearm| = {abs(l1 - l2):.3f} m"
        return (
            f"pose out of reach: the wrist pitch axis would be {dist:.3f} m from the shoulder axis, {bound} "
            f"(tool point {tool_dist:.3f} m from the waist axis at shoulder height; "
            f"full reach {self._reach:.3f} m)"
        )


__all__ = ["JOINT_AXIS_ROWS", "SINGULARITY_NAMES", "TitanKinematics"]

"""Winder bodies as force components: eyelet, contact roller, package, traverse vanes.

Every body is kinematic (its motion is prescribed) and acts on the filament
through :class:`ContactBody`: for each element whose bounding box overlaps the
body's (broad phase), the nearest filament point to the body geometry is found
on the cubic element (``simulator._geometry``), the penetration
``delta = r_f + r_body - d`` (``d - (r_inner - r_f)`` for the inside contact of
an eyelet) and its rate give the normal force of the scene's law
(``simulator._contact``), and regularised Coulomb friction acts against the
sliding velocity of the *material* (mesh velocity plus transport ``v r'``)
relative to the body surface. The force ``F`` enters as the consistent load
``S(xi)^T F``. Analytic Jacobians: normal stiffness ``-f_delta n n^T``, the
geometric term ``f (I - n n^T) / d``, normal damping ``-f_deltadot n n^T`` and
the friction derivatives, all at frozen ``xi`` (exact to first order because
``xi`` is stationary at the nearest point).

Assumptions: one contact point per element and body (a wrap over a roller
spanning several elements is resolved by one point per element); bodies are
rigid; the body surface velocity is that of its rigid motion; the nearest point
on a polyline/arc is found exactly, on a cylinder via its axis segment.

Recorded rows (table ``contacts``, columns ``simulator.schema.CONTACTS``): one
per body and output instant: summed normal and friction force magnitudes [N],
signed gap [m] (negative = penetration, the smallest over the filament) and
the mesh station ``s_m`` of that point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Mapping, NamedTuple, Sequence

import numpy as np

from . import _contact_kernels as K
from ._contact import CoulombFriction, NormalLaw
from ._geometry import (ArcTarget, PointTarget, SegmentsTarget, boxes_overlap, closest_on_elements,
                        closest_on_elements_fast, element_aabbs)
from ._system import ForceComponent
from ._traverse import TraverseGeometry

__all__ = ["Shape", "RigidMotion", "ContactBody", "Eyelet", "ContactRoller", "Traverse", "VanePoses",
           "WinderSummary", "WindingPoint"]

_MARGIN_M = 2e-3


@dataclass(frozen=True)
class RigidMotion:
    """Velocity field of a rigid body surface: ``v(P) = u + w x (P - o)``.

    Attributes
    ----------
    u : ndarray of shape (3,)
        Velocity of the point ``o`` [m/s].
    w : ndarray of shape (3,)
        Angular velocity [rad/s].
    o : ndarray of shape (3,)
        Reference point [m].
    """

    u: np.ndarray
    w: np.ndarray
    o: np.ndarray

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Velocities (k, 3) [m/s] at `points` (k, 3) [m]."""
        return self.u + np.cross(self.w[None], points - self.o)

    @classmethod
    def at_rest(cls) -> "RigidMotion":
        """A fixed body (zero velocity everywhere)."""
        return cls(_ZERO3, _ZERO3, _ZERO3)


_ZERO3 = np.zeros(3)
_EVERYWHERE = (np.full(3, -np.inf), np.full(3, np.inf))


@dataclass(frozen=True)
class Shape:
    """One piece of body geometry at one instant.

    Attributes
    ----------
    label : str
        Body name written to ``contacts.body``.
    target : PointTarget or SegmentsTarget or ArcTarget
    radius_m : float
        Thickness offset (edge half thickness, cylinder radius, eyelet bore radius) [m].
    velocity : RigidMotion or callable
        ``velocity(points (k, 3)) -> (k, 3)`` surface velocity [m/s] at contact points;
        a :class:`RigidMotion` (with a point or segments target) lets the body be
        evaluated by the compiled kernels.
    inside : bool
        The filament is inside the bore (eyelet) rather than outside the body.
    axis : ndarray of shape (3,) or None
        Bore axis (unit) of an inside contact.
    """

    label: str
    target: object
    radius_m: float
    velocity: Callable[[np.ndarray], np.ndarray]
    inside: bool = False
    axis: np.ndarray | None = None


def frame_from_shapes(shapes: Sequence[Shape]) -> K.Frame | None:
    """The :class:`~simulator._contact_kernels.Frame` of `shapes`, or None if one of them is
    not compiled (an arc target or a velocity that is not a :class:`RigidMotion`)."""
    segs, ranges, rows = [], [], []
    m = 0
    for sh in shapes:
        tg = sh.target
        if not isinstance(sh.velocity, RigidMotion):
            return None
        if isinstance(tg, SegmentsTarget):
            seg = np.concatenate([tg.A, tg.B], axis=1)
        elif isinstance(tg, PointTarget):
            seg = np.concatenate([tg.p, tg.p])[None]
        else:
            return None
        lo, hi = tg.aabb()
        axis = sh.axis if sh.inside else _ZERO3
        v = sh.velocity
        rows.append(np.concatenate([[sh.radius_m, float(sh.inside)], axis, v.u, v.w, v.o, lo, hi]))
        segs.append(seg)
        ranges.append((m, m + len(seg)))
        m += len(seg)
    if not rows:
        return K.Frame(np.zeros((0, 6)), np.zeros((0, 2), np.int64), np.zeros((0, K.SH_SIZE)), ())
    return K.Frame(np.concatenate(segs), np.asarray(ranges, np.int64), np.stack(rows),
                   tuple(sh.label for sh in shapes))


@dataclass(frozen=True)
class _Hits:
    """Nearest points of one shape (filtered to the candidate elements)."""

    label: str
    element: np.ndarray
    xi: np.ndarray
    gap: np.ndarray
    n: np.ndarray
    dist: np.ndarray
    contact: np.ndarray      # surface points (k, 3)
    shape: Shape
    param: np.ndarray        # body parameter at the nearest point (arc length along a polyline/arc)


class _Contacts(NamedTuple):
    """The contact points of one body at one state (either evaluation path; a named tuple,
    as it is made at every evaluation).

    ``rows`` (k, ``_contact_kernels.N_COLS``) as laid out by the ``COL_*``
    columns; ``labels[owners[p]]`` is the body name of point ``p``;
    ``dissipated`` the dissipated power [W]; ``nearest`` holds ``(label, gap_m,
    element, xi)`` per queried shape (element -1: none; filled when recording).
    """

    rows: np.ndarray
    elements: np.ndarray
    owners: np.ndarray
    labels: tuple
    speed: float
    dissipated: float
    nearest: tuple = ()


def _element_boxes(model, x: np.ndarray):
    """Element coordinates (n_e, 4, 3) and their boxes, cached per state on the model
    (every contact body of a model asks for them at the same state)."""
    key = x.tobytes()
    cache = getattr(model, "_winder_boxes", None)
    if cache is None or cache[0] != key:
        E = x[model.element_coordinates].reshape(model.n_elements, 4, 3)
        lo, hi = element_aabbs(E, model.element_length_m)
        cache = (key, E, lo, hi)
        model._winder_boxes = cache
    return cache[1], cache[2], cache[3]


def _body_tangent(shape: Shape, param: np.ndarray, k: int) -> np.ndarray:
    """Unit tangent (k, 3) of the body at its nearest points (bore axis for a bore)."""
    tg = shape.target
    if shape.inside:
        return np.broadcast_to(shape.axis, (k, 3))
    if isinstance(tg, SegmentsTarget):
        j = np.clip(np.searchsorted(tg.s0, param, side="right") - 1, 0, len(tg.s0) - 1)
        return tg.D[j] / tg.length[j, None]
    if isinstance(tg, ArcTarget):
        a = tg.a0 + param / tg.R
        return -np.sin(a)[:, None] * tg.e1 + np.cos(a)[:, None] * tg.e2
    return np.zeros((k, 3))


class ContactBody(ForceComponent):
    """Base of contact bodies; subclasses give :meth:`shapes` and :attr:`labels`.

    Parameters
    ----------
    law : NormalLaw
    friction : CoulombFriction or None

    Two evaluation paths give the same contact points to rounding: the compiled one
    (``simulator._contact_kernels``: one kernel call per body and state does the
    broad phase, the nearest points, the laws and the nodal loads) when
    :attr:`compiled` is true and the geometry (points and polylines with a
    :class:`RigidMotion`) and the laws (the registered normal laws, constant or
    linear-fit ``mu``) are of the compiled kinds; otherwise the NumPy path
    (:meth:`_detect`, :meth:`_forces`), which stays the reference.

    One evaluation serves every call at the same ``(t, x, xd)`` (force, Jacobian,
    power); the body geometry is built once per ``t`` (once for static bodies).

    Work counters: ``n_narrow`` (element narrow-phase queries), ``n_evaluations``
    (contact evaluations that were not served from the one-state cache).

    ``peak_normal_N`` maps each body name to the largest summed normal force [N]
    over the states whose power was asked for: the driver books the dissipated
    power at the end of every accepted step and at every output instant, so this
    is the peak over the accepted trajectory (not over Newton iterates or rejected
    steps), however short the impact; empty when the run books no energy.
    """

    table = "contacts"
    #: use the compiled kernels where possible (False: always the NumPy reference path)
    compiled = True
    #: the geometry does not depend on time (the frame is built once)
    static = False

    def __init__(self, law: NormalLaw, friction: CoulombFriction | None) -> None:
        self.law = law
        self.friction = friction
        self.labels: tuple[str, ...] = ()

    def bind(self, model) -> None:
        super().bind(model)
        self.r_f = model.radius_m
        self.ne = model.n_elements
        self.l = model.element_length_m
        self.n_narrow = 0
        self.n_evaluations = 0
        self._cache_key = None
        self._cache = None
        self._frame_t: float | None = None
        self._frame_val: K.Frame | None = None
        self._law_k = K.law_parameters(self.law)
        self._fric_k = K.friction_parameters(self.friction)
        if self.compiled:
            K.warm_up()         # at assembly, not in the first time step
        self._work: dict[bool, tuple] = {}      # kernel outputs per mode (forces / recording)
        self.peak_normal_N: dict[str, float] = {}

    def shapes(self, t: float, box: tuple[np.ndarray, np.ndarray]) -> Sequence[Shape]:
        """Body geometry at time `t`; bodies may omit parts outside `box` (the padded
        bounding box of the whole filament, ``(lo, hi)`` [m])."""
        raise NotImplementedError

    def frame(self, t: float) -> K.Frame | None:
        """All of the geometry at `t` as a compiled frame (None: not compilable).

        Default: :func:`frame_from_shapes` of ``shapes(t, everywhere)``; a body may
        build it directly, in the same shape order.
        """
        return frame_from_shapes(self.shapes(t, _EVERYWHERE))

    def _compiled_frame(self, t: float) -> K.Frame | None:
        if not self.compiled or self._law_k is None or self._fric_k is None:
            return None
        t = float(t)
        if self._frame_t != t and not (self.static and self._frame_t is not None):
            self._frame_val = self.frame(t)
            self._frame_t = t
        return self._frame_val

    # ------------------------------------------------------------------ detection
    def _detect(self, t: float, x: np.ndarray, *, all_elements: bool = False) -> list[_Hits]:
        E, lo, hi = _element_boxes(self.model, x)
        out = []
        pad = self.r_f + _MARGIN_M
        box = (lo.min(axis=0) - pad, hi.max(axis=0) + pad)
        if all_elements:           # recording: report the gap of every body, however far
            box = _EVERYWHERE
        for shape in self.shapes(t, box):
            if all_elements:
                idx = np.arange(self.ne)
            else:
                blo, bhi = shape.target.aabb()
                pad = shape.radius_m + self.r_f + _MARGIN_M
                idx = np.flatnonzero(boxes_overlap(lo, hi, blo, bhi, pad))
            if idx.size == 0:
                continue
            self.n_narrow += idx.size
            if isinstance(shape.target, SegmentsTarget):
                cp = closest_on_elements_fast(E, self.l, shape.target.A, shape.target.B, idx)
            elif isinstance(shape.target, PointTarget):
                p = shape.target.p[None]
                cp = closest_on_elements_fast(E, self.l, p, p, idx)
            else:
                cp = closest_on_elements(E, self.l, shape.target, elements=idx)
            dist = np.maximum(cp.dist, 1e-300)
            d = (cp.r - cp.c) / dist[:, None]
            if shape.inside:
                # only the element passing through the bore: its nearest point lies in the
                # bore's plane (within the bore radius of it); distances in that plane
                rel = cp.r - cp.c
                along = rel @ shape.axis
                keep = np.abs(along) < shape.radius_m
                rel = rel - along[:, None] * shape.axis
                dist = np.maximum(np.linalg.norm(rel, axis=1), 1e-300)
                d = rel / dist[:, None]
                gap = (shape.radius_m - self.r_f) - dist
                n = -d
            else:
                keep = slice(None)
                gap = cp.dist - shape.radius_m - self.r_f
                n = d
            contact = cp.c + shape.radius_m * d
            out.append(_Hits(shape.label, cp.element[keep], cp.xi[keep], gap[keep], n[keep],
                             dist[keep], contact[keep], shape, cp.param[keep]))
        return out

    def _forces(self, t: float, x: np.ndarray, xd: np.ndarray, hits: Sequence[_Hits]):
        """Forces of all penetrating points of `hits`, evaluated in one batch."""
        parts = [(h, h.gap < 0) for h in hits]
        parts = [(h, on) for h, on in parts if np.any(on)]
        if not parts:
            return None
        el = np.concatenate([h.element[on] for h, on in parts])
        xi = np.concatenate([h.xi[on] for h, on in parts])
        n = np.concatenate([h.n[on] for h, on in parts])
        delta = np.concatenate([-h.gap[on] for h, on in parts])
        dist = np.concatenate([h.dist[on] for h, on in parts])
        tb = np.concatenate([_body_tangent(h.shape, h.param[on], int(on.sum())) for h, on in parts])
        v_body = np.concatenate([h.shape.velocity(h.contact[on]) for h, on in parts])
        inside = np.concatenate([np.full(int(on.sum()), h.shape.inside) for h, on in parts])
        owner = np.concatenate([np.full(int(on.sum()), i) for i, (h, on) in enumerate(parts)])
        kin = self.model.evaluate(el, xi, x, xd, t)
        speed = self.model.transport(t)[0]
        v_mesh = kin.velocity - speed * kin.slope
        delta_dot = -np.einsum("ki,ki->k", n, v_mesh - v_body)
        f, fd, fv = self.law.evaluate(delta, delta_dot)
        F = f[:, None] * n
        ft = np.zeros_like(F)
        fric = None
        v_rel = kin.velocity - v_body
        if self.friction is not None:
            v_t = v_rel - np.einsum("ki,ki->k", v_rel, n)[:, None] * n
            ft, dft_dv, dft_dfn = self.friction.evaluate(f, v_t)
            F = F + ft
            fric = (dft_dv, dft_dfn)
        return dict(el=el, xi=xi, n=n, f=f, fd=fd, fv=fv, F=F, ft=ft, fric=fric, kin=kin, dist=dist,
                    speed=speed, inside=inside, v_rel=v_rel, delta_dot=delta_dot, delta=delta, tb=tb,
                    owner=owner, labels=[h.label for h, _ in parts])

    def _pack(self, c) -> np.ndarray:
        """Contact rows (k, N_COLS) of a :meth:`_forces` result (the NumPy path)."""
        k = c["el"].size
        rows = np.zeros((k, K.N_COLS))
        rows[:, K.COL_XI] = c["xi"]
        rows[:, K.COL_N:K.COL_N + 3] = c["n"]
        rows[:, K.COL_F], rows[:, K.COL_FD], rows[:, K.COL_FV] = c["f"], c["fd"], c["fv"]
        rows[:, K.COL_LOAD:K.COL_LOAD + 3] = c["F"]
        rows[:, K.COL_FT:K.COL_FT + 3] = c["ft"]
        if c["fric"] is not None:
            rows[:, K.COL_DFT_DV:K.COL_DFT_DV + 9] = c["fric"][0].reshape(k, 9)
            rows[:, K.COL_DFT_DFN:K.COL_DFT_DFN + 3] = c["fric"][1]
        rows[:, K.COL_DIST] = c["dist"]
        rows[:, K.COL_INSIDE] = c["inside"]
        rows[:, K.COL_TB:K.COL_TB + 3] = c["tb"]
        rows[:, K.COL_SLOPE:K.COL_SLOPE + 3] = c["kin"].slope
        rows[:, K.COL_VREL:K.COL_VREL + 3] = c["v_rel"]
        rows[:, K.COL_DELTA], rows[:, K.COL_DELTA_DOT] = c["delta"], c["delta_dot"]
        rows[:, K.COL_ELASTIC] = self.law.evaluate(c["delta"], np.zeros_like(c["delta"]))[0]
        n0 = self.model.shape_functions(c["xi"])[0]
        rows[:, K.COL_NODAL:] = (n0[:, :, None] * c["F"][:, None, :]).reshape(k, 12)
        return rows

    def _evaluate(self, t: float, x: np.ndarray, xd: np.ndarray, *, record: bool = False) -> _Contacts:
        """The contact points at one state, by the compiled path if possible."""
        speed = self.model.transport(t)[0]
        frame = self._compiled_frame(t)
        if frame is None:
            hits = self._detect(t, x, all_elements=record)
            nearest = tuple(_nearest_of(h) for h in hits)
            c = self._forces(t, x, xd, hits)
            if c is None:
                return _Contacts(np.zeros((0, K.N_COLS)), np.zeros(0, int), np.zeros(0, int), (), speed, 0.0,
                                 nearest)
            rows = self._pack(c)
            diss = float(np.sum((rows[:, K.COL_F] - rows[:, K.COL_ELASTIC]) * rows[:, K.COL_DELTA_DOT]))
            diss -= float(np.sum(np.einsum("ki,ki->k", c["ft"], c["v_rel"])))
            return _Contacts(rows, c["el"], c["owner"], tuple(c["labels"]), speed, diss, nearest)
        work = self._work.get(record)
        if work is None or len(work[3]) != len(frame.labels):
            work = self._work[record] = K.work_arrays(len(frame.labels), self.ne)
        rows, el, owners, best, n_narrow, n_clamped, first, diss = K.evaluate_frame(
            frame, x, xd, n_elements=self.ne, length_m=self.l, radius_m=self.r_f, speed_m_s=speed,
            margin_m=_MARGIN_M, law=self._law_k, friction=self._fric_k, all_elements=record, out=work)
        self.n_narrow += n_narrow
        if n_clamped:
            self.friction.mu.count_clamped(n_clamped, first)
        nearest = tuple((label, b[0], int(b[1]), b[2]) for label, b in zip(frame.labels, best)) if record else ()
        return _Contacts(rows, el, owners, frame.labels, speed, diss, nearest)

    def _all(self, t, x, xd) -> _Contacts:
        key = (float(t), x.tobytes(), xd.tobytes())
        if key != self._cache_key:
            self.n_evaluations += 1
            self._cache = self._evaluate(t, x, xd)
            self._cache_key = key
        return self._cache

    # ------------------------------------------------------------- ForceComponent
    def add_force(self, t, q, v, Q) -> None:
        c = self._all(t, q, v)
        if not c.elements.size:
            return
        if self.compiled:
            K.add_nodal_loads(Q, c.elements, c.rows)
        else:
            np.add.at(Q, (6 * c.elements[:, None] + _DOF12).ravel(), c.rows[:, K.COL_NODAL:].ravel())

    def add_jacobians(self, t, q, v, acc) -> bool:
        c = self._all(t, q, v)
        k = c.elements.size
        if k == 0:
            return True
        blocks = K.jacobian_blocks if self.compiled else K.jacobian_blocks_numpy
        kq, kv = blocks(c.rows, self.l, c.speed, self.friction is not None)
        dofs = (6 * c.elements[:, None] + _DOF12).reshape(k, 4, 3)
        rows = np.broadcast_to(dofs[:, :, :, None, None], (k, 4, 3, 4, 3))
        cols = np.broadcast_to(dofs[:, None, None, :, :], (k, 4, 3, 4, 3))
        acc.add_q(rows, cols, kq)
        acc.add_v(rows, cols, kv)
        return True

    def power(self, t, q, v) -> Mapping[str, float]:
        """Dissipated power [W]: the damping part of the normal force and friction.

        Also books :attr:`peak_normal_N` (the driver asks at every accepted step)."""
        c = self._all(t, q, v)
        if c.elements.size:
            per_label: dict[str, float] = {}
            for owner, f in zip(c.owners.tolist(), c.rows[:, K.COL_F].tolist()):
                per_label[c.labels[owner]] = per_label.get(c.labels[owner], 0.0) + f
            for label, f in per_label.items():
                if f > self.peak_normal_N.get(label, 0.0):
                    self.peak_normal_N[label] = f
        return {"dissipated": c.dissipated}

    def record(self, t, q, v) -> list[dict]:
        c = self._evaluate(t, q, v, record=True)
        normal: dict[str, float] = {}
        friction: dict[str, float] = {}
        ft = np.linalg.norm(c.rows[:, K.COL_FT:K.COL_FT + 3], axis=1)
        for owner, f_n, f_t in zip(c.owners.tolist(), c.rows[:, K.COL_F].tolist(), ft.tolist()):
            label = c.labels[owner]
            normal[label] = normal.get(label, 0.0) + f_n
            friction[label] = friction.get(label, 0.0) + f_t
        rows = []
        for label, gap, element, xi in c.nearest:
            found = element >= 0
            rows.append({"t_s": float(t), "body": label, "normal_N": normal.get(label, 0.0),
                         "friction_N": friction.get(label, 0.0), "gap_m": float(gap) if found else math.inf,
                         "s_m": float((element + xi) * self.l) if found else math.nan})
        seen = {row["body"] for row in rows}
        for label in self.labels:
            if label not in seen:
                rows.append({"t_s": float(t), "body": label, "normal_N": 0.0, "friction_N": 0.0,
                             "gap_m": math.inf, "s_m": math.nan})
        return rows


_DOF12 = np.arange(12)


def _nearest_of(h: _Hits) -> tuple:
    """``(label, gap, element, xi)`` of the nearest point of one shape's hits (element -1 if none)."""
    if not h.gap.size:
        return h.label, math.inf, -1, 0.0
    i = int(np.argmin(h.gap))
    return h.label, float(h.gap[i]), int(h.element[i]), float(h.xi[i])


class Eyelet(ContactBody):
    """Guide eyelet: a bore of radius `bore_radius_m` the filament passes through.

    The centre is fixed or moves as ``centre + amplitude sin(2 pi f t)`` per
    axis. Contact is the inside contact of the filament with the bore (a ring
    of axis `axis`): the element passing through the bore's plane, with the
    distance measured in that plane.
    """

    def __init__(self, law, friction, *, centre_m, bore_radius_m: float, axis=(0.0, 0.0, 1.0),
                 amplitude_m=(0.0, 0.0, 0.0), frequency_hz: float = 0.0, name: str = "eyelet") -> None:
        super().__init__(law, friction)
        self.axis = np.asarray(axis, float) / np.linalg.norm(axis)
        self.centre = np.asarray(centre_m, float)
        self.bore = float(bore_radius_m)
        self.amp = np.asarray(amplitude_m, float)
        self.w = 2 * math.pi * float(frequency_hz)
        self.name = name
        self.labels = (name,)
        self.static = not (np.any(self.amp) and self.w)

    def position(self, t: float) -> np.ndarray:
        return self.centre + self.amp * math.sin(self.w * t)

    def shapes(self, t, box):
        vel = self.amp * self.w * math.cos(self.w * t)
        return [Shape(self.name, PointTarget(self.position(t)), self.bore, RigidMotion(vel, _ZERO3, _ZERO3),
                      True, self.axis)]


class ContactRoller(ContactBody):
    """Rigid rotating cylinder (contact roller or package surface).

    Parameters
    ----------
    centre_m : (3,)
        A point on the axis, mid-length [m].
    axis : (3,)
        Axis direction (normalised here).
    radius_m, length_m : float
        Radius and axial length [m].
    surface_speed_m_s : float
        Surface speed [m/s]; the sense of rotation is chosen at bind time so that
        the surface moves with the filament material where it is nearest to
        Node 1 (a roller driven without slip by the filament/package).
    """

    static = True

    def __init__(self, law, friction, *, centre_m, axis, radius_m: float, length_m: float,
                 surface_speed_m_s: float, name: str) -> None:
        super().__init__(law, friction)
        self.centre = np.asarray(centre_m, float)
        self.axis = np.asarray(axis, float) / np.linalg.norm(axis)
        self.radius = float(radius_m)
        self.half = 0.5 * float(length_m)
        self.surface_speed = float(surface_speed_m_s)
        self.name = name
        self.labels = (name,)
        self.target = SegmentsTarget(self.centre - self.half * self.axis, self.centre + self.half * self.axis)
        self.omega = 0.0

    def bind(self, model) -> None:
        super().bind(model)
        p1 = model.positions(model.x0)[0]
        flow = np.sign(model.transport.speed_m_s or 1.0) * model.slopes(model.x0)[0]
        rel = p1 - self.centre
        radial = rel - (rel @ self.axis) * self.axis
        sense = np.sign(np.cross(self.axis, radial) @ flow) or 1.0
        self.omega = sense * self.surface_speed / self.radius
        self.motion = RigidMotion(_ZERO3, self.omega * self.axis, self.centre)

    def shapes(self, t, box):
        return [Shape(self.name, self.target, self.radius, self.motion)]


class Traverse(ContactBody):
    """The six vanes of a :class:`~simulator._traverse.TraverseGeometry` and its guide slot.

    Bodies are named ``vane_A1`` .. ``vane_B3`` and ``slot_1``, ``slot_2`` (the
    two sides of the guide slot: straight edges along the path at ``y_path +-
    (gap/2 + edge radius)``, at the traverse plane and at both blade planes, so
    a vane cannot drag the filament out of the path across it; ``gap`` is the
    filament diameter plus ``slot_clearance_m``).
    """

    def __init__(self, law, friction, geometry: TraverseGeometry, *, slot_clearance_m: float,
                 slot_edge_radius_m: float = 5e-4, name: str = "traverse") -> None:
        super().__init__(law, friction)
        self.geometry = geometry
        self.name = name
        self.clearance = float(slot_clearance_m)
        self.slot_edge = float(slot_edge_radius_m)
        self.labels = tuple(f"vane_{r.name}{k + 1}" for r in geometry.rotors for k in range(r.n_vanes)) \
            + (("slot_1", "slot_2") if self.clearance >= 0 else ())

    def bind(self, model) -> None:
        super().bind(model)
        g = self.geometry
        half = g.stroke_m / 2 + 0.01
        self.slots = []
        if self.clearance >= 0:
            off = self.r_f + self.clearance / 2 + self.slot_edge
            # the guide plate spans both blade planes: edges at the plane and at each blade plane
            zs = sorted({g.z_plane_m} | {float(r.pivot[2]) for r in g.rotors})
            for sgn, label in ((1.0, "slot_1"), (-1.0, "slot_2")):
                y = g.y_path_m + sgn * off
                seg = SegmentsTarget([[-half, y, z] for z in zs], [[half, y, z] for z in zs])
                self.slots.append(Shape(label, seg, self.slot_edge, RigidMotion.at_rest()))
        self._slot_frame = frame_from_shapes(self.slots)
        self._template = self._frame_template()

    def _vanes(self, rotor, t: float):
        """Vane angles (n,) [rad], blade vertices (n, p, 3) [m] and surface motion of all
        vanes of `rotor` at `t` (the one description of the vane geometry)."""
        blade = rotor.blade
        phis = rotor.vane_angles(t)
        c, s_ = np.cos(phis)[:, None], np.sin(phis)[:, None]
        u, w = blade.points_uw[:, 0][None], blade.points_uw[:, 1][None]
        px = rotor.pivot[0] + u * c - w * s_
        py = rotor.pivot[1] + u * s_ + w * c
        pts = np.stack([px, py, np.full(px.shape, rotor.pivot[2])], axis=2)
        motion = RigidMotion(_ZERO3, np.array([0.0, 0.0, rotor.omega_rad_s * rotor.clock(t)[1]]), rotor.pivot)
        return phis, pts, motion

    def shapes(self, t, box):
        out = list(self.slots)
        lo, hi = box
        for rotor in self.geometry.rotors:
            blade = rotor.blade
            r_out = blade.edge_radius_m
            phis, pts, motion = self._vanes(rotor, t)
            # blade ends at every vane angle at once; skip vanes whose box misses the filament's
            for k, phi in enumerate(phis):
                px, py = pts[k, :, 0], pts[k, :, 1]
                if (px.max() + r_out < lo[0] or px.min() - r_out > hi[0] or
                        py.max() + r_out < lo[1] or py.min() - r_out > hi[1] or
                        rotor.pivot[2] + r_out < lo[2] or rotor.pivot[2] - r_out > hi[2]):
                    continue
                if blade.arc is None:
                    target = SegmentsTarget.polyline(pts[k])
                else:
                    uc, wc, R, a0, a1 = blade.arc
                    cen = rotor.to_world(np.array([[uc, wc]]), float(phi))[0]
                    cs, sn = math.cos(phi), math.sin(phi)
                    target = ArcTarget(cen, R, [cs, sn, 0.0], [-sn, cs, 0.0], a0, a1)
                out.append(Shape(f"vane_{rotor.name}{k + 1}", target, blade.edge_radius_m, motion))
        return out

    def frame(self, t):
        """:func:`frame_from_shapes` of ``shapes(t, everywhere)``, with the vane rows written by
        one kernel per rotor into a copy of the time-independent rows (None for arc blades)."""
        if self._template is None:
            return None
        seg, ranges, shp, labels = self._template
        seg, shp = seg.copy(), shp.copy()
        j, g = len(self._slot_frame.segments), len(self._slot_frame.labels)
        for rotor in self.geometry.rotors:
            uw = rotor.blade.points_uw
            K.place_vanes(rotor.vane_angles(t), uw, rotor.pivot, rotor.omega_rad_s * rotor.clock(t)[1],
                          seg, shp, j, g)
            j += rotor.n_vanes * (len(uw) - 1)
            g += rotor.n_vanes
        return K.Frame(seg, ranges, shp, labels)

    def _frame_template(self):
        """Time-independent part of :meth:`frame` (slots; vane radii, pivots; ranges; labels)."""
        rotors = self.geometry.rotors
        if any(r.blade.arc is not None for r in rotors):
            return None
        segs, ranges, rows = [self._slot_frame.segments], [self._slot_frame.ranges], [self._slot_frame.shapes]
        labels = self._slot_frame.labels
        m = len(self._slot_frame.segments)
        for rotor in rotors:
            n, p = rotor.n_vanes, len(rotor.blade.points_uw)
            segs.append(np.zeros((n * (p - 1), 6)))
            start = m + (p - 1) * np.arange(n)
            ranges.append(np.stack([start, start + p - 1], axis=1))
            m += n * (p - 1)
            row = np.zeros(K.SH_SIZE)
            row[K.SH_RADIUS] = rotor.blade.edge_radius_m
            row[K.SH_O:K.SH_O + 3] = rotor.pivot
            rows.append(np.tile(row, (n, 1)))
            labels += tuple(f"vane_{rotor.name}{k + 1}" for k in range(n))
        return (np.concatenate(segs), np.concatenate(ranges).astype(np.int64), np.concatenate(rows), labels)


class VanePoses(ForceComponent):
    """Records the pose of every vane (table ``vanes``); adds no force."""

    name = "vanes"
    table = "vanes"

    def __init__(self, geometry: TraverseGeometry) -> None:
        self.geometry = geometry

    def add_force(self, t, q, v, Q) -> None:
        return None

    def add_jacobians(self, t, q, v, acc) -> bool:
        return True

    def record(self, t, q, v) -> list[dict]:
        rows = []
        for rotor in self.geometry.rotors:
            for k, phi in enumerate(rotor.vane_angles(t)):
                rows.append({"t_s": float(t), "rotor": rotor.name, "vane": k + 1,
                             "theta_rad": float(phi), "pivot_x_m": float(rotor.pivot[0]),
                             "pivot_y_m": float(rotor.pivot[1]), "pivot_z_m": float(rotor.pivot[2])})
        return rows


class WindingPoint(ForceComponent):
    """The winding point: the filament is laid on the package at Node 1.

    Node 1 sits in the nip between contact roller and package (its coordinates
    across the package axis are fixed by the scene); along the package axis
    (unit `axis`) it is held by friction of the nip, ``F = -mu N u / sqrt(u^2
    + v_reg^2)``, where ``u`` is the axial component of the *material* velocity
    at Node 1 (mesh velocity plus transport) and ``N`` the nip force (the
    contact roller's pressing force). Far above the tension, this makes the
    material leave the span with no axial slip: the lay point then moves so that
    the filament is laid along the helix, trailing the traverse (the drag lag
    ``v_t a / v`` over the free length ``a`` to the traverse).

    Parameters
    ----------
    axis : (3,)
        Package axis direction.
    normal_force_N, mu : float
    regularisation_m_s : float
        ``v_reg`` [m/s]; the nip acts as a viscous damper ``mu N / v_reg`` below it.
    """

    name = "winding_point"
    table = "contacts"

    def __init__(self, *, axis, normal_force_N: float, mu: float, regularisation_m_s: float) -> None:
        self.axis = np.asarray(axis, float) / np.linalg.norm(axis)
        self.N = float(normal_force_N)
        self.mu = float(mu)
        self.v_reg = float(regularisation_m_s)

    def bind(self, model) -> None:
        super().bind(model)
        self.idx = model.node_coordinates(0)

    def _u(self, t, q, v):
        speed = self.model.transport(t)[0]
        return float(self.axis @ (v[self.idx[:3]] + speed * q[self.idx[3:]])), speed

    def _force(self, u: float) -> float:
        return -self.mu * self.N * u / math.sqrt(u * u + self.v_reg ** 2)

    def add_force(self, t, q, v, Q) -> None:
        u, _ = self._u(t, q, v)
        Q[self.idx[:3]] += self._force(u) * self.axis

    def add_jacobians(self, t, q, v, acc) -> bool:
        u, speed = self._u(t, q, v)
        dfdu = -self.mu * self.N * self.v_reg ** 2 / (u * u + self.v_reg ** 2) ** 1.5
        blk = dfdu * np.outer(self.axis, self.axis)
        rows = np.repeat(self.idx[:3], 3)
        acc.add_v(rows, np.tile(self.idx[:3], 3), blk.ravel())
        acc.add_q(rows, np.tile(self.idx[3:], 3), (speed * blk).ravel())
        return True

    def power(self, t, q, v) -> Mapping[str, float]:
        u, _ = self._u(t, q, v)
        return {"dissipated": -self._force(u) * u}

    def record(self, t, q, v) -> list[dict]:
        u, _ = self._u(t, q, v)
        return [{"t_s": float(t), "body": "winding_point", "normal_N": self.N,
                 "friction_N": abs(self._force(u)), "gap_m": 0.0, "s_m": 0.0}]


class WinderSummary(ForceComponent):
    """Adds no force; after a run derives ``events`` and the winder summary entries.

    Added once per model by the winder sections. ``summarise`` returns the
    ``events`` table (``simulator._events.contact_events``) and the summary keys
    ``reversing_gaps_s`` (list [s]), ``reversals``, ``max_vane_contact_force_N``
    (the largest normal force of one vane at the end of any accepted step or at
    an output instant, from :attr:`ContactBody.peak_normal_N`; over the output
    instants only if the run books no energy, and then an impact shorter than
    the output interval is under-sampled), ``tension_statistics`` (per node,
    over the run and after the start-up) and ``traverse`` (geometry of the vanes
    for rendering, see ``simulator.schema``).
    """

    name = "winder_summary"

    def add_force(self, t, q, v, Q) -> None:
        return None

    def add_jacobians(self, t, q, v, acc) -> bool:
        return True

    def summarise(self, tables: Mapping[str, list], result) -> tuple[dict, dict]:
        import pandas as pd

        from . import schema
        from ._events import contact_events, reversals, tension_statistics

        summary: dict = {}
        out: dict = {}
        rows = tables.get("contacts", [])
        contacts = pd.DataFrame(rows, columns=list(schema.CONTACTS)) if rows else pd.DataFrame(
            columns=list(schema.CONTACTS))
        out["events"] = contact_events(contacts)
        rev = reversals(contacts)
        summary["reversals"] = rev
        summary["reversing_gaps_s"] = [r["gap_s"] for r in rev]
        vane = contacts[contacts["body"].astype(str).str.startswith("vane_")]
        peaks = [f for comp in self.model.components if isinstance(comp, ContactBody)
                 for label, f in comp.peak_normal_N.items() if label.startswith("vane_")]
        sampled = [float(vane["normal_N"].max())] if len(vane) else []
        summary["max_vane_contact_force_N"] = max(sampled + peaks + [0.0])
        t_s = np.asarray(result.t_s)
        if t_s.size:
            ne = self.model.n_elements
            rows_t = []
            for t, q, v in zip(t_s, np.asarray(result.q), np.asarray(result.v)):
                ten = self.model.tension(float(t), q, v, (0.0, 1.0))
                nodal = np.empty(ne + 1)
                nodal[0], nodal[-1] = ten[0, 0], ten[-1, 1]
                nodal[1:-1] = 0.5 * (ten[1:, 0] + ten[:-1, 1])
                rows_t.append(nodal)
            l = self.model.element_length_m
            tab = pd.DataFrame({"t_s": np.repeat(t_s, ne + 1), "s_m": np.tile(np.arange(ne + 1) * l, t_s.size),
                                "tension_N": np.concatenate(rows_t)})
            ramp = getattr(self.model.transport, "ramp_s", 0.0)
            after = min(ramp + 1e-3, 0.5 * float(t_s[-1]))
            summary["tension_statistics"] = {"whole_run": tension_statistics(tab, l),
                                             "after_startup": tension_statistics(tab, l, after_s=after)}
        for comp in self.model.components:
            if isinstance(comp, Traverse):
                summary["traverse"] = comp.geometry.describe()
        return out, summary

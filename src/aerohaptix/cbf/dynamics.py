"""Double-integrator dynamics, frames and the exponential CBF rows.

State ``x = (q, v)``, input ``u`` = acceleration: ``q' = v``, ``v' = u``.  For a
barrier ``h(q)`` (relative degree 2) the exponential CBF condition is

    grad_h . u + v^T Hess(h) v + k2 grad_h . v + k1 h >= 0,

one row ``A u >= b`` per obstacle with ``A = grad_h`` and
``b = -(v^T H v + k2 grad_h . v + k1 h)`` (:func:`ecbf_rows`).  ``yaw`` rotates the
body frame (FLU) about world z; body-frame rendering uses :func:`world_to_body`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from aerohaptix.cbf.barriers import MAX_MAGNITUDE, BarrierValues, CBFError, _vec3

__all__ = [
    "Bounds",
    "DoubleIntegrator",
    "State",
    "as_state",
    "body_to_world",
    "ecbf_rows",
    "world_to_body",
    "yaw_matrix",
]


@dataclass(frozen=True, slots=True)
class State:
    """UAV state: position ``q`` (m, world, z up), velocity ``v`` (m/s), ``yaw`` (rad).

    Validated once at construction (finite 3-vectors, finite yaw).
    """

    q: np.ndarray
    v: np.ndarray
    yaw: float = 0.0

    def __post_init__(self) -> None:
        q = np.array(_vec3("state.q", self.q, MAX_MAGNITUDE))
        v = np.array(_vec3("state.v", self.v, MAX_MAGNITUDE))
        try:
            yaw = float(self.yaw)
        except (TypeError, ValueError) as err:
            raise CBFError("expected a number", field="state.yaw", value=self.yaw) from err
        if not math.isfinite(yaw):
            raise CBFError("must be finite", field="state.yaw", value=self.yaw)
        q.setflags(write=False)
        v.setflags(write=False)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "v", v)
        object.__setattr__(self, "yaw", yaw)


_new_object = object.__new__
_set_slot = object.__setattr__


def _trusted_state(q: np.ndarray, v: np.ndarray, yaw: float) -> State:
    """A :class:`State` without re-validating: for a caller that has checked every value itself.

    ``q`` and ``v`` must be read-only float64 3-vectors and every component of
    ``q``, ``v`` within :data:`MAX_MAGNITUDE`, ``yaw`` a finite float: what
    ``State.__post_init__`` would check.  The frame step (:mod:`aerohaptix.loop.step`)
    checks them once per frame on the plain floats it logs, so the frame does not
    pay the constructor's checks and copies a second time (about 3 us of a
    30-100 us frame).
    """
    s = _new_object(State)
    _set_slot(s, "q", q)
    _set_slot(s, "v", v)
    _set_slot(s, "yaw", yaw)
    return s


def as_state(state: Any) -> State:
    """A :class:`State` from a State, a ``(q, v)`` / ``(q, v, yaw)`` tuple or a mapping."""
    if isinstance(state, State):
        return state
    if isinstance(state, dict):
        return State(state["q"], state["v"], state.get("yaw", 0.0))
    if isinstance(state, tuple | list) and len(state) in (2, 3):
        return State(*state)
    raise CBFError("expected State, (q, v) or (q, v, yaw)", field="state", value=state)


def yaw_matrix(yaw: float) -> np.ndarray:
    """Rotation about world z by ``yaw`` (body to world; columns are the body axes)."""
    c = math.cos(yaw)
    s = math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def world_to_body(vec: Any, yaw: float) -> np.ndarray:
    """World-frame vectors (..., 3) to the body frame FLU (R(yaw)^T vec)."""
    return np.asarray(vec, dtype=np.float64) @ yaw_matrix(yaw)


def body_to_world(vec: Any, yaw: float) -> np.ndarray:
    """Body-frame vectors (..., 3) to the world frame (R(yaw) vec)."""
    return np.asarray(vec, dtype=np.float64) @ yaw_matrix(yaw).T


@dataclass(frozen=True, slots=True)
class Bounds:
    """Box bounds ``lower <= u <= upper`` on the input (``inf`` allowed)."""

    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self) -> None:
        lo = np.broadcast_to(np.asarray(self.lower, dtype=np.float64), (3,)).copy()
        hi = np.broadcast_to(np.asarray(self.upper, dtype=np.float64), (3,)).copy()
        if np.isnan(lo).any() or np.isnan(hi).any():
            raise CBFError("bounds must not be NaN", field="bounds", value=(lo, hi))
        if np.any(lo > hi) or np.any(lo == np.inf) or np.any(hi == -np.inf):
            raise CBFError("need lower <= upper with finite feasible values", field="bounds", value=(lo, hi))
        lo.setflags(write=False)
        hi.setflags(write=False)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)

    @classmethod
    def symmetric(cls, limit: Any) -> Bounds:
        """``-limit <= u <= limit`` (scalar or per axis, > 0)."""
        lim = np.broadcast_to(np.asarray(limit, dtype=np.float64), (3,))
        if not np.all(lim > 0):
            raise CBFError("limit must be > 0", field="bounds.limit", value=limit)
        return cls(-lim, lim)

    def clip(self, u: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(u, self.lower), self.upper)


def ecbf_rows(values: BarrierValues, v: np.ndarray, k1: Any, k2: Any) -> tuple[np.ndarray, np.ndarray]:
    """The exponential CBF rows ``A u >= b`` of every obstacle at once.

    ``A = grad_h`` (M, 3); ``b = -(v^T H v + k2 grad_h . v + k1 h)`` (M,).
    ``k1``, ``k2`` scalars or (M,) arrays.
    """
    a = values.grad
    b = -(values.curv + k2 * (a @ v) + k1 * values.h)
    return a, b


class DoubleIntegrator:
    """Exact zero-order-hold double integrator: ``q += v dt + u dt^2 / 2``, ``v += u dt``."""

    def __init__(self, dt: float) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise CBFError("dt must be finite and > 0", field="dt", value=dt)
        self.dt = float(dt)

    def step(self, state: State, u: Any) -> State:
        """The state after one step of constant acceleration ``u`` (yaw unchanged)."""
        u = _vec3("u", u)
        dt = self.dt
        return State(state.q + state.v * dt + 0.5 * dt * dt * u, state.v + dt * u, state.yaw)

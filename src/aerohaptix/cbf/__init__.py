"""Control-barrier-function haptic rendering: barriers, MultiCBF and the global CBF.

Pure computation, no I/O.  Typical use::

    from aerohaptix.cbf import MultiCBF, Obstacles, Superellipsoids, State
    obstacles = Obstacles(superellipsoids=Superellipsoids.from_boxes(centers, half_extents))
    renderer = MultiCBF(layout, preset="paper")
    fb = renderer.render(State(q, v, yaw), u_ref, obstacles)
    vest.set(fb.levels)             # per-actuator levels 0..15, layout order
    u = fb.u_safe                   # global safe input (status in fb.status)

Public API (stable; see docs/cbf.md):

- ``State(q, v, yaw=0.0)``; ``Bounds(lower, upper)``; ``DoubleIntegrator.step``.
- Barrier kinds (struct of arrays, validated once): ``Planes``, ``Superellipsoids``,
  ``Cylinders``, ``Distances``, ``PointCloud``; container ``Obstacles``;
  ``Obstacles.evaluate(q, v, sensing_range=inf) -> BarrierValues``.
- ``ecbf_rows(values, v, k1, k2) -> (A, b)``: rows ``A u >= b``.
- ``project_halfspaces(A, b, u_ref, bounds=None) -> (u_safe_i, violated, infeasible)``.
- ``Feedback``: levels (N,) int 0..15 in layout order, frequency, u_ref, u_safe, status,
  active, gated, u_safe_i (M, 3), violated, infeasible, in_range, magnitude, level,
  actuator (M,), force.
- ``GlobalCBF(preset="default", **options).solve(state, u_ref, obstacles, *, force=False)
  -> GlobalResult`` (u_safe, status, active, slack, force);
  ``solve_qp(A, b, u_ref, bounds=None, *, warm_start=None) -> GlobalResult``.
- ``MultiCBF(layout_or_directions, preset="default", **options)``
  ``.render(state, u_ref, obstacles, *, force=False) -> Feedback``; ``.force(...)``.
- ``force_feedback(u_safe, u_ref, yaw, gain=2.0, axes="body", limit=None)``.
- ``Preset``, ``PRESETS``, ``get_preset(name)``; ``SolverStatus``; ``CBFError``.

Speed: with numba installed, ``render`` and ``solve`` run one compiled kernel per
frame (``_kernels``, same results as the numpy code to 1e-12); without it, or with
``AEROHAPTIX_NO_NUMBA=1``, the numpy code runs.
"""

from aerohaptix.cbf.barriers import (
    BarrierValues,
    CBFError,
    Cylinders,
    Distances,
    Obstacles,
    Planes,
    PointCloud,
    Superellipsoids,
)
from aerohaptix.cbf.dynamics import (
    Bounds,
    DoubleIntegrator,
    State,
    body_to_world,
    ecbf_rows,
    world_to_body,
    yaw_matrix,
)
from aerohaptix.cbf.global_cbf import (
    GlobalCBF,
    GlobalResult,
    SolverStatus,
    force_feedback,
    solve_qp,
)
from aerohaptix.cbf.multicbf import Feedback, MultiCBF, project_halfspaces
from aerohaptix.cbf.presets import PRESETS, Preset, get_preset

__all__ = [
    "BarrierValues",
    "Bounds",
    "CBFError",
    "Cylinders",
    "Distances",
    "DoubleIntegrator",
    "Feedback",
    "GlobalCBF",
    "GlobalResult",
    "MultiCBF",
    "Obstacles",
    "PRESETS",
    "Planes",
    "PointCloud",
    "Preset",
    "SolverStatus",
    "State",
    "Superellipsoids",
    "body_to_world",
    "ecbf_rows",
    "force_feedback",
    "get_preset",
    "project_halfspaces",
    "solve_qp",
    "world_to_body",
    "yaw_matrix",
]

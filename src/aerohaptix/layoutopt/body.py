"""Body surfaces for layout optimisation, and the paper's initial 46-actuator grid.

Two kinds of :class:`Body`, same interface (body frame FLU, metres):

* :class:`ParametricBody`: an upper-body surface of horizontal superelliptic cross
  sections whose half-depth, half-width and exponent follow a smooth profile over the
  torso height, driven by chest and waist circumference, shoulder width and torso
  height (adult defaults). Closed by elliptic domes at the hips and at the base of the
  neck, so it is watertight and star-shaped from its reference point. Nearest-point
  projection is exact on the analytic surface (k-d tree start, Gauss-Newton in the
  surface parameters); pure numpy/scipy.
* :class:`MeshBody`: a scanned body or mannequin loaded from OBJ, STL or PLY through
  trimesh (imported lazily), see :func:`load_body_mesh`.

Every body has a ``reference`` point, the egocentre from which an unbiased person
perceives a vibration's direction (see :func:`geometric_direction`), and the landmark
heights ``waist_z`` and ``shoulder_z`` that :func:`initial_grid` uses.
"""

from __future__ import annotations

import math
import os
from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from aerohaptix._optional import require

__all__ = [
    "Body",
    "BodyError",
    "InitialGrid",
    "MeshBody",
    "ParametricBody",
    "body_from_dict",
    "geometric_direction",
    "initial_grid",
    "load_body_mesh",
]


class BodyError(ValueError):
    """Bad body parameters or a body file that cannot be used (names field or file)."""


class Body(ABC):
    """A closed body surface in the body frame (FLU, metres)."""

    reference: np.ndarray
    waist_z: float
    shoulder_z: float

    @abstractmethod
    def project(self, points: Any) -> np.ndarray:
        """Nearest points on the surface, (N, 3)."""

    @abstractmethod
    def normals(self, points: Any) -> np.ndarray:
        """Outward unit normals at (the nearest surface points of) ``points``, (N, 3)."""

    @abstractmethod
    def contains(self, points: Any) -> np.ndarray:
        """Boolean (N,): inside the body."""

    @abstractmethod
    def raycast(self, origins: Any, directions: Any) -> tuple[np.ndarray, np.ndarray]:
        """First surface hit of each ray: (points (N, 3), hit (N,) bool)."""

    @abstractmethod
    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """A watertight triangle mesh (vertices (V, 3), faces (F, 3)) for drawing."""

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (what :func:`body_from_dict` rebuilds)."""

    @property
    @abstractmethod
    def bounds(self) -> np.ndarray:
        """(2, 3): min and max corner."""

    @property
    def shoulder_half_width(self) -> float:
        """Half the width of the body at shoulder height (m)."""
        o = np.array([[self.reference[0], self.reference[1], self.shoulder_z]] * 2)
        pts, hit = self.raycast(o, np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]]))
        if not hit.all():
            raise BodyError("body: no surface beside the axis at shoulder height")
        return float((pts[0, 1] - pts[1, 1]) / 2.0)

    def distance(self, points: Any) -> np.ndarray:
        """Signed distance to the surface (m): positive outside, negative inside."""
        p = _points(points)
        q = self.project(p)
        d = np.linalg.norm(p - q, axis=1)
        return np.where(self.contains(p), -d, d)


def _points(points: Any, name: str = "points") -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 3:
        raise BodyError(f"{name}: expected shape (N, 3), got {np.shape(points)}")
    if not np.all(np.isfinite(p)):
        raise BodyError(f"{name}: contains non-finite values")
    return p


def geometric_direction(body: Body, points: Any) -> np.ndarray:
    """Direction an unbiased person perceives from a body point: from the reference point.

    The unit vector from ``body.reference`` (the egocentre, on the torso axis at mid
    height for :class:`ParametricBody`) to the point. Unlike the surface normal it maps
    the surface one-to-one onto the sphere (the body is star-shaped from that point),
    so every direction has exactly one place on the body.
    """
    v = _points(points) - body.reference
    n = np.linalg.norm(v, axis=1, keepdims=True)
    if np.any(n < 1e-9):
        raise BodyError("points: a point coincides with the body reference point")
    return v / n


# --------------------------------------------------------------------------- parametric

# profile keys over normalised height u (0 = hips, 1 = base of the neck)
_U_BOTTOM_CAP = 0.06
_U_WAIST = 0.12
_U_CHEST = 0.55
_U_SHOULDER = 0.82
_U_REFERENCE = 0.5
_DEPTH_RATIO = {"waist": 0.78, "chest": 0.72, "shoulder": 0.50}
_EXPONENT = {"waist": 2.3, "chest": 2.6, "shoulder": 2.4}
_HIP_FLARE = 1.04


def _superellipse_perimeter(a: float, b: float, n: float, m: int = 4096) -> float:
    al = np.linspace(0.0, 2.0 * math.pi, m + 1)
    r = (np.abs(np.cos(al) / a) ** n + np.abs(np.sin(al) / b) ** n) ** (-1.0 / n)
    x, y = r * np.cos(al), r * np.sin(al)
    return float(np.sum(np.hypot(np.diff(x), np.diff(y))))


@dataclass(frozen=True)
class _Profile:
    u: np.ndarray
    a: np.ndarray
    b: np.ndarray
    n: np.ndarray


class ParametricBody(Body):
    """Parametric upper body (superelliptic cross sections), adult defaults.

    ``chest_circumference`` and ``waist_circumference`` (m) fix the cross sections at
    the chest and the waist, ``shoulder_width`` (m, acromion to acromion) the width at
    the shoulder line, ``torso_height`` (m) the distance from the hips to the base of
    the neck. The reference point is the origin, on the torso axis at mid height; z
    runs from ``-torso_height/2`` to ``+torso_height/2``.
    """

    def __init__(
        self,
        chest_circumference: float = 0.96,
        waist_circumference: float = 0.82,
        shoulder_width: float = 0.42,
        torso_height: float = 0.60,
    ) -> None:
        vals = {
            "chest_circumference": (chest_circumference, 0.5, 1.8),
            "waist_circumference": (waist_circumference, 0.4, 1.8),
            "shoulder_width": (shoulder_width, 0.25, 0.7),
            "torso_height": (torso_height, 0.35, 0.9),
        }
        for name, (v, lo, hi) in vals.items():
            if not isinstance(v, int | float) or not math.isfinite(v) or not lo <= v <= hi:
                raise BodyError(f"body: {name} must be a number in [{lo}, {hi}] m, got {v!r}")
        self.chest_circumference = float(chest_circumference)
        self.waist_circumference = float(waist_circumference)
        self.shoulder_width = float(shoulder_width)
        self.torso_height = float(torso_height)
        self.reference = np.zeros(3)
        self.reference.setflags(write=False)
        h = self.torso_height
        self.bottom_z = -_U_REFERENCE * h
        self.top_z = (1.0 - _U_REFERENCE) * h
        self.waist_z = self._z(_U_WAIST)
        self.shoulder_z = self._z(_U_SHOULDER)
        self._profile = self._make_profile()
        from scipy.interpolate import PchipInterpolator

        pr = self._profile
        self._ia = PchipInterpolator(pr.u, pr.a)
        self._ib = PchipInterpolator(pr.u, pr.b)
        self._in = PchipInterpolator(pr.u, pr.n)

    # -- profile
    def _z(self, u: Any) -> Any:
        return self.bottom_z + np.asarray(u) * self.torso_height if np.ndim(u) else (
            self.bottom_z + float(u) * self.torso_height)

    def _u(self, z: Any) -> np.ndarray:
        return (np.asarray(z, dtype=float) - self.bottom_z) / self.torso_height

    def _make_profile(self) -> _Profile:
        def section(circ: float, key: str) -> tuple[float, float, float]:
            n = _EXPONENT[key]
            k = _DEPTH_RATIO[key]
            b = circ / _superellipse_perimeter(k, 1.0, n)
            return k * b, b, n

        aw, bw, nw = section(self.waist_circumference, "waist")
        ac, bc, nc = section(self.chest_circumference, "chest")
        bs = self.shoulder_width / 2.0
        as_ = _DEPTH_RATIO["shoulder"] * bs
        if as_ > ac:
            as_ = ac
        ns = _EXPONENT["shoulder"]
        u = np.array([0.0, _U_WAIST, _U_CHEST, _U_SHOULDER, 1.0])
        a = np.array([aw * _HIP_FLARE, aw, ac, as_, as_])
        b = np.array([bw * _HIP_FLARE, bw, bc, bs, bs])
        n = np.array([nw, nw, nc, ns, ns])
        return _Profile(u, a, b, n)

    @staticmethod
    def _cap(u: np.ndarray) -> np.ndarray:
        u = np.clip(u, 0.0, 1.0)
        c = np.ones_like(u)
        top = u > _U_SHOULDER
        t = (u[top] - _U_SHOULDER) / (1.0 - _U_SHOULDER)
        c[top] = np.sqrt(np.clip(1.0 - t * t, 0.0, 1.0))
        bot = u < _U_BOTTOM_CAP
        t = (_U_BOTTOM_CAP - u[bot]) / _U_BOTTOM_CAP
        c[bot] = np.sqrt(np.clip(1.0 - t * t, 0.0, 1.0))
        return c

    def radius(self, alpha: Any, u: Any) -> np.ndarray:
        """Horizontal distance from the axis to the surface at azimuth ``alpha``, height ``u``."""
        al = np.asarray(alpha, dtype=float)
        uu = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        a, b, n = self._ia(uu), self._ib(uu), self._in(uu)
        r = (np.abs(np.cos(al) / a) ** n + np.abs(np.sin(al) / b) ** n) ** (-1.0 / n)
        return r * self._cap(np.atleast_1d(uu)).reshape(np.shape(uu))

    def surface(self, u: Any, alpha: Any) -> np.ndarray:
        """Surface points S(u, alpha), shape broadcast(u, alpha) + (3,)."""
        u, alpha = np.broadcast_arrays(np.asarray(u, float), np.asarray(alpha, float))
        r = self.radius(alpha, u)
        return np.stack([r * np.cos(alpha), r * np.sin(alpha), self._z(u)], axis=-1)

    # -- queries
    def contains(self, points: Any) -> np.ndarray:
        p = _points(points)
        u = self._u(p[:, 2])
        rho = np.hypot(p[:, 0], p[:, 1])
        al = np.arctan2(p[:, 1], p[:, 0])
        inside = (u > 0.0) & (u < 1.0)
        r = self.radius(al, u)
        return inside & (rho < r)

    @cached_property
    def _tree(self) -> tuple[Any, np.ndarray, np.ndarray]:
        from scipy.spatial import cKDTree

        uu = np.linspace(0.0, 1.0, 241)
        aa = np.linspace(-math.pi, math.pi, 360, endpoint=False)
        U, A = np.meshgrid(uu, aa, indexing="ij")
        pts = self.surface(U, A).reshape(-1, 3)
        return cKDTree(pts), U.ravel(), A.ravel()

    def _closest_params(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tree, U, A = self._tree
        _, idx = tree.query(p)
        u = U[idx].copy()
        al = A[idx].copy()
        q = self.surface(u, al)
        d2 = np.sum((q - p) ** 2, axis=1)
        mu = np.full(len(p), 1e-6)
        h = 1e-6
        for _ in range(30):
            su = (self.surface(np.clip(u + h, 0, 1), al) - self.surface(np.clip(u - h, 0, 1), al))
            su /= (np.clip(u + h, 0, 1) - np.clip(u - h, 0, 1))[:, None]
            sa = (self.surface(u, al + h) - self.surface(u, al - h)) / (2 * h)
            r = q - p
            g = np.stack([np.sum(su * r, 1), np.sum(sa * r, 1)], 1)
            juu = np.sum(su * su, 1)
            jaa = np.sum(sa * sa, 1)
            jua = np.sum(su * sa, 1)
            tr = juu + jaa
            m = mu * tr + 1e-18
            det = (juu + m) * (jaa + m) - jua**2
            du = -((jaa + m) * g[:, 0] - jua * g[:, 1]) / det
            da = -(-jua * g[:, 0] + (juu + m) * g[:, 1]) / det
            un = np.clip(u + du, 0.0, 1.0)
            an = al + da
            qn = self.surface(un, an)
            dn = np.sum((qn - p) ** 2, axis=1)
            better = dn <= d2
            u = np.where(better, un, u)
            al = np.where(better, an, al)
            q = np.where(better[:, None], qn, q)
            d2 = np.where(better, dn, d2)
            mu = np.where(better, mu * 0.3, mu * 10.0)
            if np.all(np.abs(du) + np.abs(da) < 1e-12):
                break
        return q, u, al

    def project(self, points: Any) -> np.ndarray:
        p = _points(points)
        q, _, _ = self._closest_params(p)
        return q

    def _normal_at_surface(self, q: np.ndarray) -> np.ndarray:
        x, y, z = q[:, 0], q[:, 1], q[:, 2]
        rho = np.hypot(x, y)
        al = np.arctan2(y, x)
        u = self._u(z)
        h = 1e-6
        r_a = (self.radius(al + h, u) - self.radius(al - h, u)) / (2 * h)
        z_lo = self._z(np.clip(u - h, 0, 1))
        z_hi = self._z(np.clip(u + h, 0, 1))
        r_z = (self.radius(al, self._u(z_hi)) - self.radius(al, self._u(z_lo))) / np.maximum(
            z_hi - z_lo, 1e-12)
        safe = np.maximum(rho, 1e-12)
        g = np.stack([x / safe + r_a * y / safe**2, y / safe - r_a * x / safe**2, -r_z], 1)
        n = g / np.linalg.norm(g, axis=1, keepdims=True)
        pole = rho < 1e-7
        n[pole] = np.where((u[pole] > 0.5)[:, None], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0])
        return n

    def normals(self, points: Any) -> np.ndarray:
        return self._normal_at_surface(self.project(points))

    def raycast(self, origins: Any, directions: Any) -> tuple[np.ndarray, np.ndarray]:
        o = _points(origins, "origins")
        d = _points(directions, "directions")
        if len(o) != len(d):
            raise BodyError("raycast: origins and directions differ in length")
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        t = np.linspace(0.0, 2.0, 401)
        pts = o[:, None, :] + t[None, :, None] * d[:, None, :]
        inside = self.contains(pts.reshape(-1, 3)).reshape(len(o), len(t))
        change = inside[:, 1:] != inside[:, :1]
        hit = change.any(axis=1)
        k = np.argmax(change, axis=1)
        lo, hi = t[k], t[k + 1]
        start = inside[:, 0]
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            pm = o + mid[:, None] * d
            same = self.contains(pm) == start
            lo = np.where(same, mid, lo)
            hi = np.where(same, hi, mid)
        out = o + (0.5 * (lo + hi))[:, None] * d
        # snap onto the analytic surface
        out[hit] = self.project(out[hit]) if hit.any() else out[hit]
        out[~hit] = np.nan
        return out, hit

    def mesh(self, n_u: int = 60, n_alpha: int = 96) -> tuple[np.ndarray, np.ndarray]:
        uu = np.linspace(0.0, 1.0, n_u + 1)[1:-1]
        aa = np.linspace(-math.pi, math.pi, n_alpha, endpoint=False)
        U, A = np.meshgrid(uu, aa, indexing="ij")
        ring = self.surface(U, A).reshape(-1, 3)
        bottom = np.array([[0.0, 0.0, self.bottom_z]])
        top = np.array([[0.0, 0.0, self.top_z]])
        verts = np.vstack([ring, bottom, top])
        ib, it = len(ring), len(ring) + 1
        faces = []
        m = len(uu)
        for i in range(m - 1):
            for j in range(n_alpha):
                a0 = i * n_alpha + j
                a1 = i * n_alpha + (j + 1) % n_alpha
                b0 = a0 + n_alpha
                b1 = a1 + n_alpha
                faces.append((a0, a1, b1))
                faces.append((a0, b1, b0))
        for j in range(n_alpha):
            faces.append((ib, (j + 1) % n_alpha, j))
            k = (m - 1) * n_alpha
            faces.append((it, k + j, k + (j + 1) % n_alpha))
        return verts, np.asarray(faces, dtype=np.int64)

    @cached_property
    def _bounds(self) -> np.ndarray:
        v, _ = self.mesh(40, 72)
        return np.stack([v.min(0), v.max(0)])

    @property
    def bounds(self) -> np.ndarray:
        return self._bounds.copy()

    @property
    def shoulder_half_width(self) -> float:
        return float(self.radius(math.pi / 2, _U_SHOULDER))

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "parametric",
            "chest_circumference": self.chest_circumference,
            "waist_circumference": self.waist_circumference,
            "shoulder_width": self.shoulder_width,
            "torso_height": self.torso_height,
        }

    def __repr__(self) -> str:
        return (f"ParametricBody(chest={self.chest_circumference}, waist="
                f"{self.waist_circumference}, shoulders={self.shoulder_width}, "
                f"height={self.torso_height})")


# --------------------------------------------------------------------------- mesh


class MeshBody(Body):
    """A triangle-mesh body (trimesh), e.g. a scanned mannequin.

    ``reference`` defaults to the centre of the bounding box; ``waist_z`` and
    ``shoulder_z`` default to 15 % and 82 % of the height, which suits a torso-only
    mesh; for a full-body scan give them (and the reference) explicitly.
    """

    def __init__(
        self,
        mesh: Any,
        *,
        reference: Any = None,
        waist_z: float | None = None,
        shoulder_z: float | None = None,
        source: str = "<mesh>",
        transform: dict[str, Any] | None = None,
    ) -> None:
        self._mesh = mesh
        self.source = source
        self._transform = transform or {}
        lo, hi = np.asarray(mesh.bounds, dtype=float)
        self._bounds = np.stack([lo, hi])
        ref = (lo + hi) / 2.0 if reference is None else np.asarray(reference, dtype=float)
        if ref.shape != (3,):
            raise BodyError(f"{source}: reference must be 3 numbers, got {reference!r}")
        self.reference = ref
        self.reference.setflags(write=False)
        h = hi[2] - lo[2]
        self.waist_z = float(lo[2] + 0.15 * h if waist_z is None else waist_z)
        self.shoulder_z = float(lo[2] + 0.82 * h if shoulder_z is None else shoulder_z)
        if not mesh.is_watertight:
            import warnings

            warnings.warn(f"{source}: mesh is not watertight; inside tests may be wrong",
                          stacklevel=2)

    @property
    def trimesh(self) -> Any:
        """The underlying ``trimesh.Trimesh``."""
        return self._mesh

    def project(self, points: Any) -> np.ndarray:
        q, _, _ = self._mesh.nearest.on_surface(_points(points))
        return np.asarray(q, dtype=float)

    def normals(self, points: Any) -> np.ndarray:
        _, _, tri = self._mesh.nearest.on_surface(_points(points))
        return np.asarray(self._mesh.face_normals[tri], dtype=float)

    def contains(self, points: Any) -> np.ndarray:
        return np.asarray(self._mesh.contains(_points(points)), dtype=bool)

    def distance(self, points: Any) -> np.ndarray:
        # trimesh's signed distance is positive inside; ours is positive outside
        return -np.asarray(self._mesh.nearest.signed_distance(_points(points)), dtype=float)

    def raycast(self, origins: Any, directions: Any) -> tuple[np.ndarray, np.ndarray]:
        o = _points(origins, "origins")
        d = _points(directions, "directions")
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        locs, ray_idx, _ = self._mesh.ray.intersects_location(o, d, multiple_hits=True)
        out = np.full((len(o), 3), np.nan)
        best = np.full(len(o), np.inf)
        for loc, r in zip(locs, ray_idx, strict=True):
            t = float(np.dot(loc - o[r], d[r]))
            if 1e-9 < t < best[r]:
                best[r] = t
                out[r] = loc
        return out, np.isfinite(best)

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self._mesh.vertices, float), np.asarray(self._mesh.faces, np.int64)

    @property
    def bounds(self) -> np.ndarray:
        return self._bounds.copy()

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "mesh",
            "path": self.source,
            **self._transform,
            "reference": [float(v) for v in self.reference],
            "waist_z": self.waist_z,
            "shoulder_z": self.shoulder_z,
        }


def load_body_mesh(
    path: str | os.PathLike[str],
    *,
    scale: float = 1.0,
    up: str = "z",
    reference: Any = None,
    waist_z: float | None = None,
    shoulder_z: float | None = None,
) -> MeshBody:
    """Load an OBJ, STL or PLY body mesh (trimesh) into the body frame FLU, metres.

    ``scale`` multiplies the file's units into metres (0.1 for decimetres, 0.001 for
    millimetres). ``up="z"`` takes the file as FLU already; ``up="y"`` takes it as the
    common y-up convention with the body facing +z and its left on +x (MakeHuman), and
    maps (x, y, z) to (z, x, y).
    """
    p = Path(path)
    if p.suffix.lower() not in (".obj", ".stl", ".ply"):
        raise BodyError(f"{p}: unknown mesh format {p.suffix!r}; use .obj, .stl or .ply")
    if not p.is_file():
        raise BodyError(f"{p}: no such file")
    if up not in ("z", "y"):
        raise BodyError(f"{p}: up must be 'z' or 'y', got {up!r}")
    if not (isinstance(scale, int | float) and scale > 0 and math.isfinite(scale)):
        raise BodyError(f"{p}: scale must be a positive number, got {scale!r}")
    trimesh = require("trimesh", extra="layout", purpose="loading a body mesh")
    require("rtree", extra="layout", purpose="projecting onto a body mesh")

    try:
        m = trimesh.load(p, force="mesh", process=True)
    except Exception as err:  # trimesh raises many kinds on a bad file
        raise BodyError(f"{p}: cannot read mesh: {err}") from err
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise BodyError(f"{p}: no triangles in the file")
    v = np.asarray(m.vertices, dtype=float) * float(scale)
    if up == "y":
        v = v[:, [2, 0, 1]]
    m = trimesh.Trimesh(vertices=v, faces=np.asarray(m.faces), process=True)
    return MeshBody(m, reference=reference, waist_z=waist_z, shoulder_z=shoulder_z,
                    source=str(p), transform={"scale": float(scale), "up": up})


def body_from_dict(d: dict[str, Any] | None) -> Body:
    """Rebuild a body from :meth:`Body.to_dict` (``None`` gives the default adult)."""
    if d is None:
        return ParametricBody()
    kind = d.get("kind")
    if kind == "parametric":
        keys = ("chest_circumference", "waist_circumference", "shoulder_width", "torso_height")
        unknown = set(d) - set(keys) - {"kind"}
        if unknown:
            raise BodyError(f"body: unknown field(s) {sorted(unknown)}")
        return ParametricBody(**{k: d[k] for k in keys if k in d})
    if kind == "mesh":
        if not isinstance(d.get("path"), str) or not d["path"]:
            raise BodyError(f"body: field 'path': a mesh body needs its mesh file, got {d.get('path')!r}")
        return load_body_mesh(d["path"], scale=d.get("scale", 1.0), up=d.get("up", "z"),
                              reference=d.get("reference"), waist_z=d.get("waist_z"),
                              shoulder_z=d.get("shoulder_z"))
    raise BodyError(f"body: field 'kind' must be 'parametric' or 'mesh', got {kind!r}")


# --------------------------------------------------------------------------- initial grid


@dataclass(frozen=True)
class InitialGrid:
    """The paper's initial layout on a body: positions (46, 3), names, regions."""

    positions: np.ndarray
    names: tuple[str, ...]
    regions: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.names)


def _arc_points(body: Body, z: float, offsets: np.ndarray, start: float) -> np.ndarray:
    """Points of the cross section at height z, at arc lengths ``offsets`` from azimuth start."""
    m = 361
    al = start + np.linspace(-math.pi, math.pi, m)
    c = body.reference
    if isinstance(body, ParametricBody) and abs(c[0]) < 1e-12 and abs(c[1]) < 1e-12:
        # horizontal rays from the axis hit the section at r(alpha, u) exactly (fast path)
        pts = body.surface(np.full(m, float(body._u(np.array([z]))[0])), al)
        hit = np.isfinite(pts).all(axis=1) & (np.hypot(pts[:, 0], pts[:, 1]) > 1e-6)
    else:
        o = np.tile([c[0], c[1], z], (m, 1))
        d = np.stack([np.cos(al), np.sin(al), np.zeros(m)], 1)
        pts, hit = body.raycast(o, d)
    if not hit.all():
        raise BodyError(f"body: cross section at z = {z:.3f} m is not closed around the axis")
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    s -= np.interp(0.0, al - start, s)
    out = np.empty((len(offsets), 3))
    for k in range(3):
        out[:, k] = np.interp(offsets, s, pts[:, k])
    return body.project(out)


def initial_grid(body: Body, spacing: float = 0.08) -> InitialGrid:
    """The paper's uniform 46-actuator study layout generated on ``body``.

    18 on the front and 18 on the back (6 rows of 3 columns, ``spacing`` apart along the
    surface, rows centred between waist and shoulder line), 3 on each side of the waist
    (the three lowest rows, at the side midline) and 2 on top of each shoulder
    (``spacing`` apart, the outer one 4 cm inside the shoulder edge). Order: front, back,
    left side, right side, left shoulder, right shoulder; ids are the indices.
    """
    if not (0.02 <= spacing <= 0.15):
        raise BodyError(f"spacing must be in [0.02, 0.15] m, got {spacing!r}")
    cache = body.__dict__.setdefault("_initial_grids", {})  # bodies are immutable
    if float(spacing) not in cache:
        cache[float(spacing)] = _initial_grid(body, float(spacing))
    return cache[float(spacing)]


def _initial_grid(body: Body, spacing: float) -> InitialGrid:
    zc = 0.5 * (body.waist_z + body.shoulder_z)
    rows = zc + (np.arange(6) - 2.5) * spacing
    cols = np.array([-spacing, 0.0, spacing])
    pos: list[np.ndarray] = []
    names: list[str] = []
    regions: list[str] = []
    for region, start in (("front", 0.0), ("back", math.pi)):
        for i, z in enumerate(rows[::-1]):
            p = _arc_points(body, float(z), cols if region == "front" else -cols, start)
            for j in range(3):
                pos.append(p[j])
                names.append(f"{region}-r{i}-c{j}")
                regions.append(region)
    c = body.reference
    for region, sgn in (("left", 1.0), ("right", -1.0)):
        o = np.array([[c[0], c[1], z] for z in rows[:3][::-1]])
        d = np.tile([0.0, sgn, 0.0], (3, 1))
        p, hit = body.raycast(o, d)
        if not hit.all():
            raise BodyError(f"body: no {region} side of the waist")
        for i in range(3):
            pos.append(p[i])
            names.append(f"{region}-waist-{i}")
            regions.append(region)
    w = body.shoulder_half_width
    top = float(body.bounds[1, 2]) + 0.2
    for region, sgn in (("left-shoulder", 1.0), ("right-shoulder", -1.0)):
        ys = sgn * np.array([w - 0.04 - spacing, w - 0.04])
        o = np.array([[c[0], c[1] + y, top] for y in ys])
        p, hit = body.raycast(o, np.tile([0.0, 0.0, -1.0], (2, 1)))
        if not hit.all():
            raise BodyError(f"body: no {region} surface")
        for i in range(2):
            pos.append(p[i])
            names.append(f"{region}-{i}")
            regions.append(region)
    arr = np.asarray(pos, dtype=float)
    arr.setflags(write=False)
    return InitialGrid(arr, tuple(names), tuple(regions))

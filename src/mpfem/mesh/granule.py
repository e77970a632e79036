"""Irregular, near-spherical granules as star-shaped surfaces.

A granule of mean radius R centred at c has the surface r(u) = R (1 + delta(u)) for unit directions u,
with the smooth zero-mean perturbation

    delta(u) = sum_k a_k P_{l_k}(u . n_k),     l_k >= 2,

a sum of Legendre lobes of degree l_k about random axes n_k (degree 1 would only shift the centre;
every P_l, l >= 1, integrates to zero over the sphere, so R stays the mean radius). The amplitudes
are scaled so that the root mean square of delta over the sphere equals the ``roughness``
(dimensionless; 0 gives a sphere). The surface is triangulated as an icosphere whose vertices are
moved to r(u); its enclosed volume is the granule's volume.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpfem.errors import InputError

#: Lobes per granule and their Legendre degrees (2 = ellipsoid-like, 3-4 = dents and bumps).
DEFAULT_LOBES = 6
LOBE_DEGREES = (2, 3, 4)
#: Largest roughness accepted (beyond it the shape is no longer near-spherical).
MAX_ROUGHNESS = 0.2
#: Directions used to normalise the roughness and to bound the radius.
_SAMPLE_DIRECTIONS = 4000


def fibonacci_directions(n: int) -> np.ndarray:
    """n nearly uniform unit vectors (golden-angle spiral), (n, 3)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5.0 ** 0.5) * i
    s = np.sqrt(1.0 - z * z)
    return np.column_stack([s * np.cos(phi), s * np.sin(phi), z])


def _legendre(degree: int, x: np.ndarray) -> np.ndarray:
    return np.polynomial.legendre.legval(x, np.eye(degree + 1)[degree])


def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: (vertices (n, 3), outward faces (k, 3)), k = 20 * 4**subdivisions."""
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=int(subdivisions), radius=1.0)
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)


@dataclass(frozen=True)
class Granule:
    """A star-shaped granule: ``center`` (3,) mm, mean ``radius`` mm, lobes (see module docstring):
    ``axes`` (K, 3) unit vectors, ``degrees`` (K,) int, ``amplitudes`` (K,) dimensionless."""

    center: np.ndarray
    radius: float
    axes: np.ndarray
    degrees: np.ndarray
    amplitudes: np.ndarray

    def relative_radius(self, directions: np.ndarray) -> np.ndarray:
        """1 + delta(u) for unit ``directions`` (n, 3)."""
        directions = np.asarray(directions, dtype=np.float64)
        out = np.ones(directions.shape[0])
        for n_k, l_k, a_k in zip(self.axes, self.degrees, self.amplitudes):
            out += a_k * _legendre(int(l_k), directions @ n_k)
        return out

    def radius_at(self, directions: np.ndarray) -> np.ndarray:
        """Surface radius r(u) (mm) in unit ``directions`` (n, 3)."""
        return self.radius * self.relative_radius(directions)

    def max_radius(self) -> float:
        """An upper bound (mm, +1 % margin over a dense sampling) of r(u)."""
        return float(1.01 * self.radius_at(fibonacci_directions(_SAMPLE_DIRECTIONS)).max())

    def contains(self, points: np.ndarray) -> np.ndarray:
        """True for points (n, 3) mm strictly inside the smooth surface."""
        d = np.asarray(points, dtype=np.float64) - self.center
        rho = np.linalg.norm(d, axis=1)
        u = d / np.where(rho > 0, rho, 1.0)[:, None]
        return rho < self.radius_at(u)

    def surface(self, subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """Triangulated surface (vertices (n, 3) mm, outward faces (k, 3)), k = 20 * 4**subdivisions."""
        u, faces = icosphere(subdivisions)
        return self.center + u * self.radius_at(u)[:, None], faces

    def moved(self, center) -> "Granule":
        return Granule(np.asarray(center, dtype=np.float64), self.radius, self.axes, self.degrees, self.amplitudes)


def random_granule(rng: np.random.Generator, radius: float, roughness: float,
                   center=(0.0, 0.0, 0.0), lobes: int = DEFAULT_LOBES) -> Granule:
    """A granule of mean ``radius`` (mm) whose RMS radial deviation is ``roughness`` (relative)."""
    if not radius > 0:
        raise InputError("radius", f"granule radius must be positive, got {radius} mm")
    if not 0.0 <= roughness <= MAX_ROUGHNESS:
        raise InputError("roughness", f"{roughness} is outside [0, {MAX_ROUGHNESS}]",
                         "near-spherical granules have an RMS radial deviation of a few per cent")
    axes = rng.normal(size=(lobes, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    degrees = rng.choice(np.asarray(LOBE_DEGREES), size=lobes)
    raw = rng.normal(size=lobes)
    g = Granule(np.asarray(center, dtype=np.float64), float(radius), axes, degrees, raw)
    rms = np.sqrt(np.mean((g.relative_radius(fibonacci_directions(_SAMPLE_DIRECTIONS)) - 1.0) ** 2))
    scale = roughness / rms if rms > 0 else 0.0
    return Granule(g.center, g.radius, axes, degrees, raw * scale)

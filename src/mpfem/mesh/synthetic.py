"""Synthetic X-ray CT volumes of known granules, to test the CT pipeline end to end.

The image is made the way a scanner blurs a packing: each voxel's solid fraction is the share of
``supersample``^3 sample points inside any granule (partial volume), the fraction field is
convolved with a Gaussian point-spread function of ``blur`` voxels (so granules in contact, or
closer than about a voxel, merge at their contacts as in a real scan), mapped to grey levels
``background`` .. ``foreground`` and given white noise of standard deviation ``noise`` times the
contrast. Quantised to uint8 by default, as CT exports are.

Array axes (z, y, x); voxel (k, j, i) is [i, i+1] x [j, j+1] x [k, k+1] voxels from ``origin``.
The truth (``volumes`` mm^3, ``centroids`` mm) is computed on the smooth granule surfaces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpfem.errors import InputError
from mpfem.mesh.granule import Granule

DEFAULT_BLUR = 1.0          # voxels, standard deviation of the point-spread function
DEFAULT_NOISE = 0.05        # standard deviation relative to the contrast
DEFAULT_SUPERSAMPLE = 3     # sample points per voxel edge for the partial volume
BACKGROUND_GREY = 0.2       # grey level of air, fraction of the range
FOREGROUND_GREY = 0.8       # grey level of solid, fraction of the range
#: Icosphere level of the surfaces the true volumes and centroids are computed on.
TRUTH_SUBDIVISIONS = 5


@dataclass
class SyntheticCT:
    """A synthetic scan: ``volume`` (z, y, x); ``voxel`` mm; ``origin`` (3,) mm (x, y, z) of
    voxel (0, 0, 0)'s corner; the ``granules`` and their true ``volumes`` (n,) mm^3 and
    ``centroids`` (n, 3) mm."""

    volume: np.ndarray
    voxel: float
    origin: np.ndarray
    granules: list[Granule]
    volumes: np.ndarray
    centroids: np.ndarray


def _truth(g: Granule) -> tuple[float, np.ndarray]:
    v, f = g.surface(TRUTH_SUBDIVISIONS)
    t = v[f]
    w = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])) / 6.0
    return float(w.sum()), (w[:, None] * t.sum(axis=1) / 4.0).sum(axis=0) / w.sum()


def synthetic_ct(granules: list[Granule], box_min, box_max, voxel: float, *, blur: float = DEFAULT_BLUR,
                 noise: float = DEFAULT_NOISE, supersample: int = DEFAULT_SUPERSAMPLE, seed: int = 0,
                 dtype=np.uint8) -> SyntheticCT:
    """Render ``granules`` into a CT-like volume covering the box [box_min, box_max] (mm)."""
    from scipy import ndimage

    box_min, box_max = np.asarray(box_min, dtype=np.float64), np.asarray(box_max, dtype=np.float64)
    if not voxel > 0 or np.any(box_max <= box_min):
        raise InputError("synthetic_ct", "voxel must be positive and box_max > box_min (mm)")
    nx, ny, nz = np.ceil((box_max - box_min) / voxel).astype(int)
    frac = np.zeros((nz, ny, nx), dtype=np.float32)
    s = int(supersample)
    sub = (np.arange(s) + 0.5) / s  # sample offsets inside a voxel, voxel units
    for g in granules:
        r = g.max_radius()
        lo = np.maximum(np.floor((g.center - r - box_min) / voxel).astype(int), 0)
        hi = np.minimum(np.ceil((g.center + r - box_min) / voxel).astype(int), [nx, ny, nz])
        if np.any(hi <= lo):
            continue
        ax = [box_min[d] + (np.arange(lo[d], hi[d])[:, None] + sub[None, :]).ravel() * voxel for d in range(3)]
        X, Y, Z = np.meshgrid(ax[0], ax[1], ax[2], indexing="ij")
        inside = g.contains(np.column_stack([X.ravel(), Y.ravel(), Z.ravel()]))
        n = hi - lo
        occ = inside.reshape(n[0], s, n[1], s, n[2], s).mean(axis=(1, 3, 5))  # (x, y, z)
        view = frac[lo[2]:hi[2], lo[1]:hi[1], lo[0]:hi[0]]
        view += occ.transpose(2, 1, 0).astype(np.float32)
    np.clip(frac, 0.0, 1.0, out=frac)
    if blur > 0:
        frac = ndimage.gaussian_filter(frac, blur)
    rng = np.random.default_rng(seed)
    grey = BACKGROUND_GREY + (FOREGROUND_GREY - BACKGROUND_GREY) * frac
    if noise > 0:
        grey += (noise * (FOREGROUND_GREY - BACKGROUND_GREY)) * rng.standard_normal(grey.shape, dtype=np.float32)
    dtype = np.dtype(dtype)
    if np.issubdtype(dtype, np.integer):
        top = np.iinfo(dtype).max
        volume = np.clip(np.round(grey * top), 0, top).astype(dtype)
    else:
        volume = grey.astype(dtype)
    truth = [_truth(g) for g in granules]
    return SyntheticCT(volume, float(voxel), box_min.copy(), list(granules),
                       np.array([t[0] for t in truth]), np.array([t[1] for t in truth]))

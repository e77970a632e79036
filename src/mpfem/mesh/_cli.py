"""``mpfem mesh`` and ``mpfem packing``. Heavy libraries are imported inside the handlers."""

from __future__ import annotations

import json
from pathlib import Path


# Every _cli.register has this argparse shape (kept: each adds its own options).
def register(subparsers) -> None:
    p = subparsers.add_parser(
        "mesh", help="STL or CT volume -> separated particles -> tet meshes + packing file",
        description="Mesh every particle of an STL surface (one particle or a whole packing; bodies merged "
                    "at contacts are split along their necks) or of a CT volume (.tif/.npy/.h5/.mhd/.nrrd, array axes "
                    "z, y, x). Writes one .vtu per particle and packing.json into --out.")
    p.add_argument("input", help="INPUT.stl | INPUT.tif | INPUT.npy | INPUT.h5 | INPUT.mhd | INPUT.nrrd (or a folder of .tif slices)")
    p.add_argument("--size", type=float, default=None, help="target element size, mm (default 0.3 x median radius)")
    p.add_argument("--faces", type=int, default=None, help="decimate each particle surface to N faces first")
    p.add_argument("--voxel", type=float, default=None, help="voxel edge of a volume, mm")
    p.add_argument("--downsample", type=int, default=1, help="block-average the volume by this factor first")
    p.add_argument("--threshold", type=float, default=None, help="grey level of the particle surface (default Otsu)")
    p.add_argument("--no-split-necks", action="store_true", help="keep STL bodies whole")
    p.add_argument("--refine-contacts", action="store_true", help="refine the mesh near neighbouring particles")
    p.add_argument("--keep-volume", action="store_true",
                   help="offset the remeshed boundary so each tet mesh keeps its surface's volume")
    p.add_argument("--workers", type=int, default=None, help="meshing processes (default min(2, cpus))")
    p.add_argument("--out", default=None, help="output folder (default ./<input stem>-particles)")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    p.set_defaults(func=_mesh)

    q = subparsers.add_parser("packing", help="dense random packing of irregular granules -> packing file",
                              description="Generate a dense random packing of irregular, near-spherical "
                                          "granules in a box (no overlaps), mesh it and write packing.json.")
    q.add_argument("--n", type=int, default=27, help="number of particles")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--radius", type=float, default=None, help="mean radius, mm (default 0.43)")
    q.add_argument("--spread", type=float, default=None, help="relative standard deviation of the radii")
    q.add_argument("--psd", default=None, help="size distribution instead of --radius/--spread: "
                                               "lognormal:MEAN,SD (mm) or a CSV of radii (mm)")
    q.add_argument("--material-fraction", default=None, metavar="NAME=F,NAME=F",
                   help="label the particles with materials by volume fraction (summing to 1), drawn with --seed; "
                        "the compaction file's [material.NAME] tables give their properties")
    q.add_argument("--roughness", type=float, default=None, help="relative RMS deviation from a sphere")
    q.add_argument("--density", type=float, default=None, help="target relative density (stops earlier if jammed)")
    q.add_argument("--box", type=float, nargs=3, default=None, metavar=("LX", "LY", "LZ"), help="fixed box, mm")
    q.add_argument("--cylinder", type=float, nargs=2, default=None, metavar=("D", "H"),
                   help="fill a cylinder (a die) of diameter D and height H, mm, along z, instead of a box")
    q.add_argument("--periodic", action="store_true",
                   help="a periodic box (the periodic cell's packing): no walls, no overlaps across the faces "
                        "either; an error if the granules jam before --density (default 0.55)")
    q.add_argument("--subdivisions", type=int, default=None, help="icosphere level of the surfaces (2: 320 faces)")
    q.add_argument("--workers", type=int, default=None)
    q.add_argument("--mesh", choices=("template", "each"), default="template",
                   help="template: map a gmsh mesh of the unit icosphere onto every granule (one gmsh call per "
                        "size class; default); each: mesh every granule with gmsh (--workers processes)")
    q.add_argument("--lattice", choices=("sc", "bcc", "fcc"), default=None,
                   help="a lattice of equal spheres instead (box = the periodic cell): with --cells, --radius, "
                        "--spacing, --mesh-size")
    q.add_argument("--cells", type=int, default=1, help="--lattice: N^3 unit cells")
    q.add_argument("--spacing", type=float, default=None, help="--lattice: unit-cell side, mm")
    q.add_argument("--mesh-size", type=float, default=None, help="--lattice: element edge, mm (default radius / 4)")
    q.add_argument("--symmetric", action="store_true",
                   help="--lattice: mesh one octant of the sphere and mirror it across the three coordinate "
                        "planes (a mesh that is its own mirror image)")
    q.add_argument("--out", default="packing", help="output folder")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=_packing)


def _print_table(rows, notes, out_path, packing) -> None:
    print(f"{'id':>4} {'faces':>7} {'tets':>7} {'volume mm3':>11} {'min q':>6} {'min dih':>8} {'dV %':>7}")
    for r in rows:
        print(f"{r.id:>4} {r.faces:>7} {r.tets:>7} {r.volume:>11.5f} {r.min_quality:>6.3f} "
              f"{r.min_dihedral_deg:>8.2f} {100 * r.volume_change:>7.2f}{'  cut' if getattr(r, 'cut', False) else ''}")
    tets = sum(r.tets for r in rows)
    print(f"{len(rows)} particles, {tets} tets, relative density {packing.relative_density:.4f}, "
          f"box {[round(float(x), 4) for x in packing.box_min]} - {[round(float(x), 4) for x in packing.box_max]} mm")
    for n in notes:
        print("note:", n)
    print(f"wrote {out_path}")


def _json(rows, notes, out_path, packing, extra=None) -> None:
    doc = {"particles": [{"id": r.id, "faces": r.faces, "tets": r.tets, "volume": r.volume,
                          "min_quality": r.min_quality, "min_dihedral_deg": r.min_dihedral_deg,
                          "max_aspect_ratio": r.max_aspect_ratio, "volume_change": r.volume_change}
                         for r in rows],
           "tets": sum(r.tets for r in rows), "relative_density": packing.relative_density,
           "box": {"min": [float(x) for x in packing.box_min], "max": [float(x) for x in packing.box_max]},
           "packing": str(out_path), "notes": notes,
           "quality": "min_quality = min over tets of 3 r_in / R_circ (1 = regular tet)"}
    doc.update(extra or {})
    print(json.dumps(doc, indent=1))


def _mesh(args) -> int:
    from mpfem.mesh.packing_io import write_packing
    from mpfem.mesh.pipeline import mesh_input

    src = Path(args.input)
    result = mesh_input(src, size=args.size, faces=args.faces, voxel=args.voxel, workers=args.workers,
                        refine_contacts=args.refine_contacts, downsample=args.downsample,
                        split_necks=not args.no_split_necks, threshold=args.threshold,
                        preserve_volume=args.keep_volume)
    out = Path(args.out) if args.out else Path(f"{src.stem}-particles")
    path = write_packing(result.packing, out)
    (_json if args.json else _print_table)(result.rows, result.notes, path, result.packing)
    return 0


def _packing(args) -> int:
    from mpfem.mesh.packing import assign_materials, mesh_packing, parse_material_fractions, random_packing
    from mpfem.mesh.packing_io import write_packing
    from mpfem.mesh.pipeline import ParticleRow

    fractions = parse_material_fractions(args.material_fraction) if args.material_fraction else None
    if args.lattice:
        return _lattice(args, fractions)
    if args.symmetric:
        from mpfem.errors import InputError

        raise InputError("--symmetric", "mirrors a lattice's sphere", "use it with --lattice sc|bcc|fcc")
    options = {k: v for k, v in dict(radius=args.radius, radius_spread=args.spread, roughness=args.roughness,
                                     target_density=args.density, box=args.box,
                                     subdivisions=args.subdivisions, psd=args.psd,
                                     cylinder=args.cylinder).items() if v is not None}
    if args.periodic:
        options["periodic"] = True
    gen = random_packing(args.n, seed=args.seed, **options)
    packing, meshed = mesh_packing(gen, workers=args.workers, mesh=args.mesh)
    if fractions:
        assign_materials(packing, fractions, args.seed)
    path = write_packing(packing, args.out)
    rows = [ParticleRow(k, m.faces, m.mesh.n_tets, m.mesh.n_nodes, m.volume, m.surface_volume, m.volume_change,
                        m.quality.min_radius_ratio, m.quality.min_dihedral_deg, m.quality.max_aspect_ratio)
            for k, m in enumerate(meshed)]
    notes = ["jammed before the target density" if gen.jammed else "reached the target density"]
    notes += _material_notes(packing)
    if args.json:
        _json(rows, notes, path, packing, {"seed": args.seed, "n": args.n})
    else:
        _print_table(rows, notes, path, packing)
    return 0


def _material_notes(packing) -> list[str]:
    """One note per material label: its share of the solid volume and its particle count."""
    notes = []
    for label in packing.material_labels:
        mine = [p for p in packing.particles if p.material == label]
        share = sum(p.volume for p in mine) / packing.solid_volume
        notes.append(f"material {label}: {share:.4f} of the solid volume, {len(mine)} particles")
    return notes


def _lattice(args, fractions=None) -> int:
    from mpfem.errors import InputError
    from mpfem.mesh.lattice import lattice_packing
    from mpfem.mesh.packing_io import write_packing
    from mpfem.mesh.pipeline import ParticleRow
    from mpfem.mesh.quality import quality_report

    if args.radius is None or args.spacing is None:
        raise InputError("--lattice", "needs --radius and --spacing (mm)", "e.g. --radius 0.5 --spacing 1.0")
    packing = lattice_packing(args.lattice, args.cells, args.radius, args.spacing, args.mesh_size, args.symmetric)
    if fractions:
        from mpfem.mesh.packing import assign_materials

        assign_materials(packing, fractions, args.seed)
    path = write_packing(packing, args.out)
    rows = []
    for p in packing.particles:
        q = quality_report(p.mesh)
        rows.append(ParticleRow(p.id, 0, p.mesh.n_tets, p.mesh.n_nodes, p.volume, p.volume, 0.0,
                                q.min_radius_ratio, q.min_dihedral_deg, q.max_aspect_ratio))
    notes = [packing.source] + _material_notes(packing)
    if args.json:
        _json(rows, notes, path, packing, {"lattice": args.lattice, "cells": args.cells, "symmetric": args.symmetric})
    else:
        _print_table(rows, notes, path, packing)
    return 0

"""Node-to-plane penalty kernels of rigid walls (numba, serial: a wall touches only surface
nodes, and a serial sum keeps the reaction bit-identical on any thread count).

Plane through p with unit normal n pointing into the material. For a node at x::

    gap        g   = (x - p) . n          (negative: penetration)
    normal     f_n = -k g n  if g < 0     (force on the node, N)
    energy     E_n = k g^2 / 2            (stored penalty energy, mJ)

Coulomb friction with elastic stick (tangential penalty k_t = k), carried per node::

    f_t,trial = P_t (f_t,old - k du_t),   du_t = slip increment of the node relative to the wall
    |f_t,trial| <= mu |f_n|:  stick, f_t = f_t,trial
    else:                     slip,  f_t = mu |f_n| f_t,trial / |f_t,trial|,
                              dissipation += mu |f_n| (|f_t,trial| - mu |f_n|) / k
    stored stick energy |f_t|^2 / (2 k)

With a shear cap (``tau_max``, as in particle contact) the limit is min(mu |f_n|, cap_a),
cap_a = tau_max A_a, A_a the node's tributary surface area (a third of its triangles' areas);
cap_a = inf without one. The cylinder wall uses the same law with the node's own normal
n = -side e_rho (the wall is rigid and its radial motion is along n, so the slip is the node's
own displacement increment projected on the tangent plane).
"""

from __future__ import annotations

import math

import numba as nb

from mpfem.contact._kernels import coulomb_return


@nb.njit(cache=True, inline="always")
def _stick_slip(ft, i, ki, dux, duy, duz, nx, ny, nz, limit):
    """Elastic-stick trial of node i's tangential force (ft[i] less ki times the slip, projected
    on the plane of unit normal n), returned to the Coulomb limit; stores it in ft[i] and
    returns (tx, ty, tz, dissipated)."""
    tx = ft[i, 0] - ki * dux
    ty = ft[i, 1] - ki * duy
    tz = ft[i, 2] - ki * duz
    tn = tx * nx + ty * ny + tz * nz
    tx -= tn * nx
    ty -= tn * ny
    tz -= tn * nz
    tx, ty, tz, d = coulomb_return(tx, ty, tz, limit, ki)
    ft[i, 0] = tx
    ft[i, 1] = ty
    ft[i, 2] = tz
    return tx, ty, tz, d


@nb.njit(cache=True, inline="always")
def _frictionless_pass(cand, nodes, x, px, py, pz, nx, ny, nz, k, force, gap_out, near, reach):
    """The loop of ``wall_frictionless`` (its docstring), shared with ``walls_frictionless``."""
    rx = 0.0
    ry = 0.0
    rz = 0.0
    energy = 0.0
    gmin = math.inf
    grown = 0
    for q in range(cand.shape[0]):
        i = cand[q]
        a = nodes[i]
        g = (x[a, 0] - px) * nx + (x[a, 1] - py) * ny + (x[a, 2] - pz) * nz
        gap_out[i] = g
        if g < gmin:
            gmin = g
        if g <= reach and not near[i]:
            near[i] = True
            grown += 1
        if g < 0.0:
            f = -k[i] * g
            force[a, 0] += f * nx
            force[a, 1] += f * ny
            force[a, 2] += f * nz
            rx -= f * nx
            ry -= f * ny
            rz -= f * nz
            energy += 0.5 * k[i] * g * g
    return rx, ry, rz, energy, gmin, grown


@nb.njit(cache=True)
def wall_frictionless(cand, nodes, x, px, py, pz, nx, ny, nz, k, force, gap_out, near, reach):
    """Add penalty forces of the wall's nodes nodes[cand[q]] (``cand`` increasing indices: every
    node, or those near the wall, ``contact.walls``); mark near[i] the nodes with a gap <= reach
    (mm; the wall's reach). Return (reaction on the wall Fx, Fy, Fz, stored energy, most
    negative gap of these nodes, number of nodes newly marked near). The sums run in node
    order, so a candidate list holding every node with a gap below the reach gives the bits
    of the full loop."""
    return _frictionless_pass(cand, nodes, x, px, py, pz, nx, ny, nz, k, force, gap_out, near, reach)


@nb.njit(cache=True)
def walls_frictionless(cand, cand_ptr, which, nodes, x, point0, disp, normal, k, reach, force, gap_out, near, out):
    """``wall_frictionless`` of several walls over the same ``nodes``, in one call: for each
    position j, wall w = which[j] (a row of the (W, ...) arrays) over its candidates
    cand[cand_ptr[j]:cand_ptr[j + 1]], its plane through point0[w] + disp[w] (mm) with unit
    normal normal[w], springs k[w] (N/mm), gaps gap_out[w], reach set near[w] and reach
    reach[w] (mm). The walls run in the order of ``which``, each adding to ``force`` as its own
    call would, so the forces have the bits of the calls one after another. Row w of ``out``
    (W, 6) gets (Fx, Fy, Fz, energy, most negative gap, nodes newly near) of wall w."""
    for j in range(which.shape[0]):
        w = which[j]
        rx, ry, rz, energy, gmin, grown = _frictionless_pass(
            cand[cand_ptr[j]:cand_ptr[j + 1]], nodes, x, point0[w, 0] + disp[w, 0], point0[w, 1] + disp[w, 1],
            point0[w, 2] + disp[w, 2], normal[w, 0], normal[w, 1], normal[w, 2], k[w], force, gap_out[w], near[w],
            reach[w])
        out[w, 0] = rx
        out[w, 1] = ry
        out[w, 2] = rz
        out[w, 3] = energy
        out[w, 4] = gmin
        out[w, 5] = grown


@nb.njit(cache=True)
def walls_skin_springs(cand, cand_ptr, nodes, k, near, gap, skin, k_row, k_wall):
    """``add_skin_springs`` of the walls w = 0, 1, ... of a ``walls_frictionless`` group, one
    after another (the additions of the calls in that order): wall w's springs k[w] where
    near[w] (0 elsewhere, its ``penalty_springs``) over cand[cand_ptr[w]:cand_ptr[w + 1]], gaps
    gap[w]."""
    for w in range(cand_ptr.shape[0] - 1):
        for q in range(cand_ptr[w], cand_ptr[w + 1]):
            i = cand[q]
            if gap[w, i] < skin:
                a = nodes[i]
                kw = k[w, i] if near[w, i] else 0.0
                k_row[a] += kw
                k_wall[a] += kw


@nb.njit(cache=True)
def add_skin_springs(cand, nodes, k, gap, skin, k_row, k_wall):
    """k_row[nodes[i]] += k[i] and k_wall[nodes[i]] += k[i] for i = cand[q] whose gap (mm) is
    below ``skin`` (mm): a wall's springs on the nodes touching or about to touch it
    (``solver.contact_mass``), over the nodes its last apply looped over."""
    for q in range(cand.shape[0]):
        i = cand[q]
        if gap[i] < skin:
            a = nodes[i]
            k_row[a] += k[i]
            k_wall[a] += k[i]


@nb.njit(cache=True)
# kept apart from wall_frictionless, whose loop it repeats: no friction branch runs in the frictionless loop
def wall_coulomb(nodes, x, x_prev, dpx, dpy, dpz, px, py, pz, nx, ny, nz, k, mu, cap, ft, force, gap_out):
    """Penalty normal force plus Coulomb friction with elastic stick.

    ft (s, 3) tangential force per node (state, updated in place); x_prev the node positions at
    the previous call (updated in place); (dpx, dpy, dpz) the wall's displacement increment;
    cap (s,) the shear cap per node (N, inf for none). Returns (Fx, Fy, Fz reaction on the wall,
    stored energy, dissipation increment, min gap).
    """
    rx = 0.0
    ry = 0.0
    rz = 0.0
    energy = 0.0
    dissipated = 0.0
    gmin = math.inf
    for i in range(nodes.shape[0]):
        a = nodes[i]
        g = (x[a, 0] - px) * nx + (x[a, 1] - py) * ny + (x[a, 2] - pz) * nz
        gap_out[i] = g
        if g < gmin:
            gmin = g
        dux = x[a, 0] - x_prev[i, 0] - dpx
        duy = x[a, 1] - x_prev[i, 1] - dpy
        duz = x[a, 2] - x_prev[i, 2] - dpz
        x_prev[i, 0] = x[a, 0]
        x_prev[i, 1] = x[a, 1]
        x_prev[i, 2] = x[a, 2]
        if g >= 0.0:
            ft[i, 0] = 0.0
            ft[i, 1] = 0.0
            ft[i, 2] = 0.0
            continue
        fn = -k[i] * g
        tx, ty, tz, d = _stick_slip(ft, i, k[i], dux, duy, duz, nx, ny, nz, min(mu * fn, cap[i]))
        dissipated += d
        fx = fn * nx + tx
        fy = fn * ny + ty
        fz = fn * nz + tz
        force[a, 0] += fx
        force[a, 1] += fy
        force[a, 2] += fz
        rx -= fx
        ry -= fy
        rz -= fz
        energy += 0.5 * k[i] * g * g + 0.5 * (tx * tx + ty * ty + tz * tz) / k[i]
    return rx, ry, rz, energy, dissipated, gmin


@nb.njit(cache=True)
def cylinder_contact(nodes, x, x_prev, ox, oy, oz, ex, ey, ez, radius, side, k, mu, cap, ft, force, gap_out,
                     fn_out):
    """Penalty contact with a rigid circular cylinder (axis through o along unit e), with
    Coulomb friction when mu > 0 (the law of the module docstring, normal n = -side e_rho).

    side = +1: the material is outside (a mandrel), gap g = rho - radius;
    side = -1: the material is inside (a die), g = radius - rho;
    rho the distance of the node from the axis. ft (s, 3) tangential force per node and x_prev
    (s, 3) the node positions at the previous call (state, updated in place; unused if mu = 0);
    cap (s,) shear cap per node (N, inf for none); fn_out (s,) the normal force magnitude per
    node (N, output). Returns (sum of normal force magnitudes N, axial force of the body on the
    cylinder along e N, stored energy mJ, dissipation increment mJ, most negative gap mm).
    """
    total = 0.0
    axial = 0.0
    energy = 0.0
    dissipated = 0.0
    gmin = math.inf
    for i in range(nodes.shape[0]):
        a = nodes[i]
        dx = x[a, 0] - ox
        dy = x[a, 1] - oy
        dz = x[a, 2] - oz
        t = dx * ex + dy * ey + dz * ez
        rx = dx - t * ex
        ry = dy - t * ey
        rz = dz - t * ez
        rho = math.sqrt(rx * rx + ry * ry + rz * rz)
        g = side * (rho - radius)
        gap_out[i] = g
        fn_out[i] = 0.0
        if g < gmin:
            gmin = g
        if mu > 0.0:
            dux = x[a, 0] - x_prev[i, 0]
            duy = x[a, 1] - x_prev[i, 1]
            duz = x[a, 2] - x_prev[i, 2]
            x_prev[i, 0] = x[a, 0]
            x_prev[i, 1] = x[a, 1]
            x_prev[i, 2] = x[a, 2]
        if not (g < 0.0 and rho > 0.0):
            if mu > 0.0:
                ft[i, 0] = 0.0
                ft[i, 1] = 0.0
                ft[i, 2] = 0.0
            continue
        f = -k[i] * g
        # unit normal into the material: side * e_rho
        nx = side * rx / rho
        ny = side * ry / rho
        nz = side * rz / rho
        fx = f * nx
        fy = f * ny
        fz = f * nz
        energy += 0.5 * k[i] * g * g
        if mu > 0.0:
            tx, ty, tz, d = _stick_slip(ft, i, k[i], dux, duy, duz, nx, ny, nz, min(mu * f, cap[i]))
            dissipated += d
            fx += tx
            fy += ty
            fz += tz
            energy += 0.5 * (tx * tx + ty * ty + tz * tz) / k[i]
        force[a, 0] += fx
        force[a, 1] += fy
        force[a, 2] += fz
        axial -= fx * ex + fy * ey + fz * ez
        total += f
        fn_out[i] = f
    return total, axial, energy, dissipated, gmin


@nb.njit(cache=True)
def plane_tie(nodes, x, px, py, pz, nx, ny, nz, k, force):
    """Bilateral penalty tie of nodes to a plane (a symmetry plane): f = -k g n for either sign
    of the gap g. Returns (reaction Fx, Fy, Fz on the plane, stored energy)."""
    rx = 0.0
    ry = 0.0
    rz = 0.0
    energy = 0.0
    for i in range(nodes.shape[0]):
        a = nodes[i]
        g = (x[a, 0] - px) * nx + (x[a, 1] - py) * ny + (x[a, 2] - pz) * nz
        f = -k[i] * g
        force[a, 0] += f * nx
        force[a, 1] += f * ny
        force[a, 2] += f * nz
        rx -= f * nx
        ry -= f * ny
        rz -= f * nz
        energy += 0.5 * k[i] * g * g
    return rx, ry, rz, energy

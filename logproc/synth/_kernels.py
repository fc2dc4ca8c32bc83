"""Compiled inner loops of the simulator (numba): height-field lookups, ray marching, texture
filtering. One implementation of the bilinear height serves the renderer and the public
``Scene.height_at``, so rendered geometry and ground truth cannot drift apart.

Grids are node grids: node (j, i) at ``(x0 + i * cell, y0 + j * cell)``; outside the grid
the edge values extend (clamping). The two per-pixel kernels (``trace_grid``, ``shade``) run
image rows in parallel on numba's threads (all cores unless ``NUMBA_NUM_THREADS`` says less);
the results do not depend on the thread count.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, prange

# numba's decorators are untyped; the wrappers in scene.py give the typed interface.
Array = Any


@njit(cache=True, inline="always")
def _cell(u: float, n: int) -> tuple[int, float]:
    if u < 0.0:
        u = 0.0
    elif u > n - 1.0:
        u = n - 1.0
    i = int(u)
    if i > n - 2:
        i = n - 2
    return i, u - i


@njit(cache=True)
def height(h: Array, x0: float, y0: float, cell: float, x: float, y: float) -> float:
    rows, cols = h.shape
    i, fu = _cell((x - x0) / cell, cols)
    j, fv = _cell((y - y0) / cell, rows)
    h00 = h[j, i]
    h01 = h[j, i + 1]
    h10 = h[j + 1, i]
    h11 = h[j + 1, i + 1]
    return float((h00 + fu * (h01 - h00)) * (1.0 - fv) + (h10 + fu * (h11 - h10)) * fv)


@njit(cache=True)
def height_grad(
    h: Array, x0: float, y0: float, cell: float, x: float, y: float
) -> tuple[float, float, float]:
    rows, cols = h.shape
    i, fu = _cell((x - x0) / cell, cols)
    j, fv = _cell((y - y0) / cell, rows)
    h00 = h[j, i]
    h01 = h[j, i + 1]
    h10 = h[j + 1, i]
    h11 = h[j + 1, i + 1]
    a = h01 - h00
    b = h11 - h10
    bottom = h00 + fu * a
    top = h10 + fu * b
    return bottom * (1.0 - fv) + top * fv, (a * (1.0 - fv) + b * fv) / cell, (top - bottom) / cell


@njit(cache=True)
def heights_at(h: Array, x0: float, y0: float, cell: float, xy: Array) -> Array:
    out = np.empty(xy.shape[0])
    for k in range(xy.shape[0]):
        out[k] = height(h, x0, y0, cell, xy[k, 0], xy[k, 1])
    return out


@njit(cache=True)
def heights_grads_at(h: Array, x0: float, y0: float, cell: float, xy: Array) -> tuple[Array, Array]:
    out = np.empty(xy.shape[0])
    grad = np.empty((xy.shape[0], 2))
    for k in range(xy.shape[0]):
        out[k], grad[k, 0], grad[k, 1] = height_grad(h, x0, y0, cell, xy[k, 0], xy[k, 1])
    return out, grad


@njit(cache=True)
def _march(
    ox: float, oy: float, oz: float, dx: float, dy: float, dz: float, t0: float,
    h: Array, x0: float, y0: float, cell: float, slopes: Array, tile: int,
    h_min: float, h_max: float, tol: float, max_iter: int,
) -> float:
    """First crossing of the ray with the surface (inf on a miss).

    Safe steps: over a step dt the clearance (ray z - terrain z) falls by at most
    dt * (-dz + L * |d_xy|), L the slope bound of the tiles within reach, so stepping by
    clearance / (-dz + L |d_xy|) never passes the first crossing. Newton then polishes.
    """
    if dz >= -1e-12:
        return math.inf
    t_top = (oz - h_max) / -dz
    t = max(t0, t_top, 0.0)
    t_bottom = (oz - h_min) / -dz + 1e-9
    dxy = math.sqrt(dx * dx + dy * dy)
    tile_len = tile * cell
    tr, tc = slopes.shape
    found = False
    for _ in range(max_iter):
        px = ox + t * dx
        py = oy + t * dy
        clearance = oz + t * dz - height(h, x0, y0, cell, px, py)
        if clearance <= tol:
            found = True
            break
        if t > t_bottom:
            return math.inf
        ti = int((px - x0) / cell / tile)
        tj = int((py - y0) / cell / tile)
        ti = min(max(ti, 0), tc - 1)
        tj = min(max(tj, 0), tr - 1)
        step = clearance / (-dz + slopes[tj, ti] * dxy)
        if dxy > 0.0:
            step = min(step, tile_len / dxy)
        t += step
    if not found:
        return math.inf
    t_exact = _cell_walk(ox, oy, oz, dx, dy, dz, t, h, x0, y0, cell)
    if t_exact >= 0.0:
        return t_exact
    return _polish(ox, oy, oz, dx, dy, dz, t, h, x0, y0, cell, tol)


@njit(cache=True)
def _cell_walk(
    ox: float, oy: float, oz: float, dx: float, dy: float, dz: float, t: float,
    h: Array, x0: float, y0: float, cell: float,
) -> float:
    """Exact first crossing after ``t`` (ray above the surface there), or -1 to fall back.

    Inside a cell the bilinear height along the ray is quadratic in t, so the crossing is a
    root of a quadratic; walk the cells the ray passes (a few at most from a marched start).
    """
    rows, cols = h.shape
    du = dx / cell
    dv = dy / cell
    for _ in range(16):
        u = (ox + t * dx - x0) / cell
        v = (oy + t * dy - y0) / cell
        if u < 0.0 or v < 0.0 or u >= cols - 1.0 or v >= rows - 1.0:
            return -1.0  # edge-extended region: the generic polish handles it
        i = int(u)
        j = int(v)
        fu = u - i
        fv = v - j
        # Nudge onto the cell the ray is entering when it sits exactly on an edge.
        if fu == 0.0 and du < 0.0:
            i -= 1
            fu = 1.0
        if fv == 0.0 and dv < 0.0:
            j -= 1
            fv = 1.0
        if i < 0 or j < 0:
            return -1.0
        h00 = h[j, i]
        a = h[j, i + 1] - h00
        b = h[j + 1, i] - h00
        c = h00 - h[j, i + 1] - h[j + 1, i] + h[j + 1, i + 1]
        # Parameter s from t to leave the cell.
        s_exit = math.inf
        if du > 0.0:
            s_exit = min(s_exit, (1.0 - fu) / du)
        elif du < 0.0:
            s_exit = min(s_exit, fu / -du)
        if dv > 0.0:
            s_exit = min(s_exit, (1.0 - fv) / dv)
        elif dv < 0.0:
            s_exit = min(s_exit, fv / -dv)
        # clearance(s) = z(t + s) - h(t + s) = q2 s^2 + q1 s + q0, q0 >= 0 (above).
        q0 = oz + t * dz - (h00 + a * fu + b * fv + c * fu * fv)
        q1 = dz - (a * du + b * dv + c * (fu * dv + fv * du))
        q2 = -c * du * dv
        if q0 <= 0.0:
            return t
        root = math.inf
        if abs(q2) < 1e-14 * (abs(q1) + 1e-300):
            if q1 < 0.0:
                root = -q0 / q1
        else:
            disc = q1 * q1 - 4.0 * q2 * q0
            if disc >= 0.0:
                sq = math.sqrt(disc)
                # Stable pair of roots; the smallest non-negative one is the first crossing.
                qq = -0.5 * (q1 + sq) if q1 >= 0.0 else -0.5 * (q1 - sq)
                r1 = qq / q2
                r2 = q0 / qq if qq != 0.0 else math.inf
                for rt in (r1, r2):
                    if 0.0 <= rt < root:
                        root = rt
        if root <= s_exit:
            return t + root
        if not math.isfinite(s_exit):
            return -1.0
        t = t + s_exit + 1e-12 / max(math.sqrt(du * du + dv * dv), 1e-12)
    return -1.0


@njit(cache=True)
def _polish(
    ox: float, oy: float, oz: float, dx: float, dy: float, dz: float, t: float,
    h: Array, x0: float, y0: float, cell: float, tol: float,
) -> float:
    """From ``t`` just before the first crossing (clearance in [0, tol]) to the crossing.

    Newton first; where it leaves the bracket or stalls (cell edges, grazing rays), a bracket
    from small forward steps and regula falsi (Illinois) finish the job.
    """
    t_lo = t
    tn = t
    for _ in range(8):
        hz, gx, gy = height_grad(h, x0, y0, cell, ox + tn * dx, oy + tn * dy)
        f = oz + tn * dz - hz
        if abs(f) < 1e-11:
            break
        fp = dz - gx * dx - gy * dy
        if fp >= -1e-9:
            break
        tn -= f / fp
    if t_lo - 1e-9 <= tn <= t_lo + 4.0 * tol / -dz + 1e-9:
        f = oz + tn * dz - height(h, x0, y0, cell, ox + tn * dx, oy + tn * dy)
        if abs(f) < 1e-9:
            return tn
    # Bracket: step a quarter cell at a time until the ray is below the surface.
    speed = math.sqrt(dx * dx + dy * dy + dz * dz)
    delta = 0.25 * cell / speed
    f_lo = oz + t_lo * dz - height(h, x0, y0, cell, ox + t_lo * dx, oy + t_lo * dy)
    t_hi = t_lo
    f_hi = f_lo
    for _ in range(400):
        t_hi = t_lo + delta
        f_hi = oz + t_hi * dz - height(h, x0, y0, cell, ox + t_hi * dx, oy + t_hi * dy)
        if f_hi < 0.0:
            break
        t_lo = t_hi
        f_lo = f_hi
    if f_hi >= 0.0:
        return t_lo
    side = 0
    for _ in range(100):
        tm = (t_lo * f_hi - t_hi * f_lo) / (f_hi - f_lo)
        fm = oz + tm * dz - height(h, x0, y0, cell, ox + tm * dx, oy + tm * dy)
        if abs(fm) < 1e-12 or t_hi - t_lo < 1e-13:
            return tm
        if fm > 0.0:
            t_lo, f_lo = tm, fm
            if side == 1:
                f_hi *= 0.5
            side = 1
        else:
            t_hi, f_hi = tm, fm
            if side == -1:
                f_lo *= 0.5
            side = -1
    return 0.5 * (t_lo + t_hi)


@njit(cache=True)
def trace(
    origins: Array, dirs: Array, t_start: Array,
    h: Array, x0: float, y0: float, cell: float, slopes: Array, tile: int,
    h_min: float, h_max: float, tol: float, max_iter: int,
) -> Array:
    """Ray parameters t (N,) of the first hits of rays o + t d (inf on a miss)."""
    n = dirs.shape[0]
    out = np.empty(n)
    for k in range(n):
        out[k] = _march(
            origins[k, 0], origins[k, 1], origins[k, 2], dirs[k, 0], dirs[k, 1], dirs[k, 2],
            t_start[k], h, x0, y0, cell, slopes, tile, h_min, h_max, tol, max_iter,
        )
    return out


@njit(cache=True)
def bilinear(grid: Array, x0: float, y0: float, cell: float, xy: Array) -> Array:
    """Bilinear lookup (N, C) in a float32 grid (rows, cols, C)."""
    rows, cols, ch = grid.shape
    n = xy.shape[0]
    out = np.empty((n, ch), dtype=np.float32)
    for k in range(n):
        i, fu = _cell((xy[k, 0] - x0) / cell, cols)
        j, fv = _cell((xy[k, 1] - y0) / cell, rows)
        for c in range(ch):
            top = grid[j, i, c] + fu * (grid[j, i + 1, c] - grid[j, i, c])
            bot = grid[j + 1, i, c] + fu * (grid[j + 1, i + 1, c] - grid[j + 1, i, c])
            out[k, c] = top + fv * (bot - top)
    return out


@njit(cache=True, inline="always")
def _taps(
    flat: Array, off: int, rows: int, cols: int, ch: int, u: float, v: float,
    weight: float, out: Array,
) -> None:
    """out[:ch] += weight * bilinear lookup of all channels of one pyramid level."""
    i, fu = _cell(u, cols)
    j, fv = _cell(v, rows)
    base = off + (j * cols + i) * ch
    down = cols * ch
    w00 = (1.0 - fu) * (1.0 - fv) * weight
    w01 = fu * (1.0 - fv) * weight
    w10 = (1.0 - fu) * fv * weight
    w11 = fu * fv * weight
    for c in range(ch):
        out[c] += (
            w00 * flat[base + c] + w01 * flat[base + ch + c]
            + w10 * flat[base + down + c] + w11 * flat[base + down + ch + c]
        )


@njit(cache=True, inline="always")
def _mip(
    flat: Array, offsets: Array, shapes: Array, ch: int, u0: float, v0: float,
    lod: float, out: Array,
) -> None:
    """Trilinear lookup at level-0 grid coordinates (u0, v0) into out[:ch]."""
    levels = offsets.shape[0]
    lod = min(max(lod, 0.0), levels - 1.0)
    lo = min(int(lod), max(levels - 2, 0))
    frac = lod - lo if levels > 1 else 0.0
    s0 = 0.5**lo
    for c in range(ch):
        out[c] = 0.0
    _taps(flat, offsets[lo], shapes[lo, 0], shapes[lo, 1], ch, u0 * s0, v0 * s0, 1.0 - frac, out)
    if frac > 0.0:
        _taps(
            flat, offsets[lo + 1], shapes[lo + 1, 0], shapes[lo + 1, 1], ch,
            u0 * s0 * 0.5, v0 * s0 * 0.5, frac, out,
        )


@njit(cache=True)
def trilinear(
    flat: Array, offsets: Array, shapes: Array, ch: int,
    x0: float, y0: float, texel: float, xy: Array, footprint: Array,
) -> Array:
    """Mip-mapped lookup (N, C): level log2(footprint / texel), linear between levels.

    ``flat`` holds all levels (float32, row-major (rows, cols, C) each) at ``offsets``;
    level k's node j sits at level-0 node 2^k j (cv2.pyrDown keeps even nodes).
    """
    n = xy.shape[0]
    out = np.empty((n, ch), dtype=np.float32)
    acc = np.empty(ch)
    for k in range(n):
        lod = math.log2(max(footprint[k], 1e-12) / texel)
        _mip(flat, offsets, shapes, ch, (xy[k, 0] - x0) / texel, (xy[k, 1] - y0) / texel, lod, acc)
        for c in range(ch):
            out[k, c] = acc[c]
    return out


@njit(cache=True, parallel=True)
def trace_grid(
    origin: Array, rot: Array, fx: float, fy: float, cx: float, cy: float,
    rows: Array, cols: Array, t_start: Array,
    h: Array, x0: float, y0: float, cell: float, slopes: Array, tile: int,
    h_min: float, h_max: float, tol: float, max_iter: int,
) -> Array:
    """Depths (len(rows), len(cols)) of the pixels at rows x cols (inf on a miss).

    The ray of pixel (u, v) is rot @ ((u - cx)/fx, (v - cy)/fy, 1): its t is the depth z.
    """
    out = np.empty((rows.shape[0], cols.shape[0]))
    for r in prange(rows.shape[0]):  # rows in parallel (NUMBA_NUM_THREADS)
        yc = (rows[r] - cy) / fy
        for c in range(cols.shape[0]):
            xc = (cols[c] - cx) / fx
            dx = rot[0, 0] * xc + rot[0, 1] * yc + rot[0, 2]
            dy = rot[1, 0] * xc + rot[1, 1] * yc + rot[1, 2]
            dz = rot[2, 0] * xc + rot[2, 1] * yc + rot[2, 2]
            out[r, c] = _march(
                origin[0], origin[1], origin[2], dx, dy, dz, t_start[r, c],
                h, x0, y0, cell, slopes, tile, h_min, h_max, tol, max_iter,
            )
    return out


@njit(cache=True, parallel=True)
def shade(
    origin: Array, rot: Array, fx: float, fy: float, cx: float, cy: float, depth: Array,
    normals: Array, nx0: float, ny0: float, ncell: float,
    flat: Array, offsets: Array, shapes: Array, ch: int, tx0: float, ty0: float, texel: float,
    sky: Array,
) -> tuple[Array, Array, Array, Array, Array, Array]:
    """Per pixel of a depth map (H, W): albedo (H, W, 3), light (H, W), normals (H, W, 3),
    points (H, W, 3), range (H, W) and unit view directions (H, W, 3)."""
    hgt, wid = depth.shape
    albedo = np.empty((hgt, wid, 3), dtype=np.float32)
    light = np.empty((hgt, wid), dtype=np.float32)
    nrm = np.empty((hgt, wid, 3), dtype=np.float32)
    pts = np.empty((hgt, wid, 3))
    rng_m = np.empty((hgt, wid), dtype=np.float32)
    unit = np.empty((hgt, wid, 3), dtype=np.float32)
    nrows, ncols, _ = normals.shape
    for r in prange(hgt):  # rows in parallel (NUMBA_NUM_THREADS)
        acc = np.empty(ch)
        yc = (r - cy) / fy
        for c in range(wid):
            xc = (c - cx) / fx
            dx = rot[0, 0] * xc + rot[0, 1] * yc + rot[0, 2]
            dy = rot[1, 0] * xc + rot[1, 1] * yc + rot[1, 2]
            dz = rot[2, 0] * xc + rot[2, 1] * yc + rot[2, 2]
            norm = math.sqrt(dx * dx + dy * dy + dz * dz)
            unit[r, c, 0] = dx / norm
            unit[r, c, 1] = dy / norm
            unit[r, c, 2] = dz / norm
            t = depth[r, c]
            if not math.isfinite(t):
                for k in range(3):
                    albedo[r, c, k] = sky[k]
                    pts[r, c, k] = math.nan
                    nrm[r, c, k] = 0.0
                nrm[r, c, 2] = 1.0
                light[r, c] = 1.0
                rng_m[r, c] = math.inf
                continue
            px = origin[0] + t * dx
            py = origin[1] + t * dy
            pts[r, c, 0] = px
            pts[r, c, 1] = py
            pts[r, c, 2] = origin[2] + t * dz
            rng_m[r, c] = t * norm
            i, fu = _cell((px - nx0) / ncell, ncols)
            j, fv = _cell((py - ny0) / ncell, nrows)
            n2 = 0.0
            for k in range(3):
                top = normals[j, i, k] + fu * (normals[j, i + 1, k] - normals[j, i, k])
                bot = normals[j + 1, i, k] + fu * (normals[j + 1, i + 1, k] - normals[j + 1, i, k])
                v = top + fv * (bot - top)
                nrm[r, c, k] = v
                n2 += v * v
            n1 = math.sqrt(n2)
            cos_inc = 0.0
            for k in range(3):
                nrm[r, c, k] /= n1
                cos_inc += nrm[r, c, k] * unit[r, c, k]
            # Pixel footprint: depth / fx, stretched by 1/sqrt(cos incidence) (geometric mean
            # of the two axes) -> mip level.
            footprint = t / fx / math.sqrt(max(abs(cos_inc), 0.09))
            lod = math.log2(max(footprint, 1e-12) / texel)
            _mip(flat, offsets, shapes, ch, (px - tx0) / texel, (py - ty0) / texel, lod, acc)
            albedo[r, c, 0] = acc[0]
            albedo[r, c, 1] = acc[1]
            albedo[r, c, 2] = acc[2]
            light[r, c] = acc[3]
    return albedo, light, nrm, pts, rng_m, unit


# --- environment models ---------------------------------------------------------------------


@njit(cache=True)
def underwater_direct(
    albedo: Array, light: Array, normals: Array, dirs: Array, range_m: Array, axis: Array,
    beta: Array, ambient_tint: Array, lamp_power: float, w: float, far: float,
) -> tuple[Array, Array]:
    """Direct light reaching the camera (H, W, 3) and the lamp's beam factor (H, W).

    Light = (1 - w) static + w (dim tinted ambient + lamp at the camera with a cos^8 beam and
    inverse-square fall-off), attenuated per channel over the path back to the camera.
    """
    hgt, wid, _ = albedo.shape
    out = np.empty((hgt, wid, 3), dtype=np.float32)
    spot = np.empty((hgt, wid), dtype=np.float32)
    for r in range(hgt):
        for c in range(wid):
            rr = range_m[r, c]
            if not math.isfinite(rr):
                rr = far
            cos_n = -(normals[r, c, 0] * dirs[r, c, 0] + normals[r, c, 1] * dirs[r, c, 1] + normals[r, c, 2] * dirs[r, c, 2])
            cos_n = min(max(cos_n, 0.0), 1.0)
            ca = dirs[r, c, 0] * axis[0] + dirs[r, c, 1] * axis[1] + dirs[r, c, 2] * axis[2]
            ca = min(max(ca, 0.0), 1.0)
            ca2 = ca * ca
            ca4 = ca2 * ca2
            beam = ca4 * ca4
            spot[r, c] = beam
            lamp = lamp_power * cos_n * beam / max(rr, 0.3) ** 2
            lit_static = light[r, c]
            for k in range(3):
                t = math.exp(-beta[k] * rr)
                lit = (1.0 - w) * lit_static + w * (0.35 * lit_static * ambient_tint[k] + lamp * t)
                out[r, c, k] = albedo[r, c, k] * lit * t
    return out, spot


@njit(cache=True)
def underwater_scatter(
    direct: Array, blurred: Array, range_m: Array, spot: Array, beta_veil: float,
    veil: Array, s: float, far: float,
) -> Array:
    """Forward scatter (blend toward the blurred image with distance) + backscatter veil."""
    hgt, wid, _ = direct.shape
    out = np.empty((hgt, wid, 3), dtype=np.float32)
    for r in range(hgt):
        for c in range(wid):
            rr = range_m[r, c]
            if not math.isfinite(rr):
                rr = far
            mix = min(max(1.0 - math.exp(-0.2 * s * rr), 0.0), 0.85)
            back = (0.4 + 0.6 * spot[r, c]) * (1.0 - math.exp(-beta_veil * 2.0 * rr))
            for k in range(3):
                out[r, c, k] = direct[r, c, k] * (1.0 - mix) + blurred[r, c, k] * mix + veil[k] * back
    return out


@njit(cache=True)
def sensor(img: Array, noise: Array, pre_gain: float, shot: float, read: float, post_gain: float) -> Array:
    """((img * pre_gain) + sqrt(shot * . + read^2) * noise) * post_gain, elementwise."""
    out = np.empty_like(img)
    flat_in = img.reshape(-1)
    flat_n = noise.reshape(-1)
    flat_out = out.reshape(-1)
    r2 = read * read
    for k in range(flat_in.shape[0]):
        v = flat_in[k] * pre_gain
        sigma = math.sqrt(max(v, 0.0) * shot + r2)
        flat_out[k] = (v + sigma * flat_n[k]) * post_gain
    return out


@njit(cache=True)
def image_flow(
    points: Array, hit: Array, rot: Array, trans: Array, fx: float, fy: float, cx: float, cy: float
) -> tuple[Array, Array]:
    """Pixel displacements (H, W) x2 of the points (H, W, 3) seen by each pixel, projected with
    ``cam_from_world`` = (rot, trans); 0 where a pixel sees nothing."""
    hgt, wid = hit.shape
    fu = np.zeros((hgt, wid), dtype=np.float32)
    fv = np.zeros((hgt, wid), dtype=np.float32)
    for r in range(hgt):
        for c in range(wid):
            if not hit[r, c]:
                continue
            x, y, z = points[r, c, 0], points[r, c, 1], points[r, c, 2]
            pcx = rot[0, 0] * x + rot[0, 1] * y + rot[0, 2] * z + trans[0]
            pcy = rot[1, 0] * x + rot[1, 1] * y + rot[1, 2] * z + trans[1]
            pcz = rot[2, 0] * x + rot[2, 1] * y + rot[2, 2] * z + trans[2]
            pcz = max(pcz, 1e-6)
            fu[r, c] = fx * pcx / pcz + cx - c
            fv[r, c] = fy * pcy / pcz + cy - r
    return fu, fv

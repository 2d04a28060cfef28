"""Numba kernels of the kdpar sampler: arrays and scalars in, arrays out.

The tree layout they work on is described in :mod:`kdpar.samplers.kdpar.tree`; the column
constants below index its packed arrays. Kernels (each compiled once, ``cache=True``):

* :func:`insert_points`  insert stored samples into their leaves, median-splitting leaves
  that exceed the capacity U (prepare's U_Omega random samples, a subspace's initial and
  band samples);
* :func:`split_at`       split a leaf at a given plane (the faces of a subspace box, §5.4);
* :func:`throw_darts`    one batch of §5: pop the B highest-error leaves from the heap, throw
  an (anisotropic) Poisson dart into each (eq. 2-4, §5.3), insert it, split;
* :func:`update_leaves`  write a batch's values, recompute eq. 5-8 of the touched leaves, set
  the anisotropic vectors of new leaves, push them on the heap;
* :func:`fill_band`      location-only fake samples in the border band (§5.4);
* :func:`final_split`    split every inner leaf to one sample (§6);
* :func:`accumulate`     eq. 10 (optionally sheared along motion and lens, §6.2).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from kdpar.lens import concentric_disk
from kdpar.samplers.kdpar.error import alpha_f, f_dep, f_mot, f_x, ideal_value
from kdpar.samplers.kdpar.poisson import log_poisson_radius

# node int columns (nin)
SPLIT, LEFT, PARENT, BAND, NSAMP, VER, NEW, DEPTH = 0, 1, 2, 3, 4, 5, 6, 7
NI = 8
# node float columns (nfl)
SVAL, ERR, MEAN, IDEAL, FX = 0, 1, 2, 3, 4
NF = 5
# counters (cnt)
C_NODES, C_SAMPLES, C_HEAP, C_REJECT, C_FALLBACK, C_DIRTY, C_MAXDEPTH = 0, 1, 2, 3, 4, 5, 6
NC = 7
# parameters (prm)
(P_RHO, P_U, P_EPS0, P_FS, P_DELTA, P_LOGMODE, P_BLEND, P_ANISO, P_MAXSTRETCH, P_TRIES,
 P_FSTR, P_C1, P_FOCAL, P_LENS, P_COCMIN, P_FDEP, P_FMOT, P_TDIM, P_LOGPX) = range(19)
NP = 19
# sample kinds
REAL, PENDING, LOCATION = 0, 1, 2
STACK = 512


@njit(cache=True)
def _rand(state):
    """splitmix64 -> a double in [0, 1) (the state is seeded from the keyed Philox stream)."""
    z = state[0] + np.uint64(0x9E3779B97F4A7C15)
    state[0] = z
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def _greater(k1, v1, k2, v2):
    return k1 > k2 or (k1 == k2 and v1 > v2)


@njit(cache=True)
def _heap_push(hkey, hvol, hnode, hver, cnt, key, vol, node, ver):
    i = cnt[C_HEAP]
    cnt[C_HEAP] = i + 1
    while i > 0:
        p = (i - 1) // 2
        if _greater(key, vol, hkey[p], hvol[p]):
            hkey[i] = hkey[p]
            hvol[i] = hvol[p]
            hnode[i] = hnode[p]
            hver[i] = hver[p]
            i = p
        else:
            break
    hkey[i] = key
    hvol[i] = vol
    hnode[i] = node
    hver[i] = ver


@njit(cache=True)
def _heap_pop(hkey, hvol, hnode, hver, cnt):
    node = hnode[0]
    ver = hver[0]
    n = cnt[C_HEAP] - 1
    cnt[C_HEAP] = n
    if n > 0:
        key, vol, nd, vr = hkey[n], hvol[n], hnode[n], hver[n]
        i = 0
        while True:
            c = 2 * i + 1
            if c >= n:
                break
            if c + 1 < n and _greater(hkey[c + 1], hvol[c + 1], hkey[c], hvol[c]):
                c += 1
            if _greater(hkey[c], hvol[c], key, vol):
                hkey[i] = hkey[c]
                hvol[i] = hvol[c]
                hnode[i] = hnode[c]
                hver[i] = hver[c]
                i = c
            else:
                break
        hkey[i] = key
        hvol[i] = vol
        hnode[i] = nd
        hver[i] = vr
    return node, ver


@njit(cache=True)
def _descend(nin, nfl, p, node):
    while nin[node, SPLIT] >= 0:
        node = nin[node, LEFT] + (1 if p[nin[node, SPLIT]] >= nfl[node, SVAL] else 0)
    return node


@njit(cache=True)
def _do_split(lo, hi, aniso, nin, nfl, slots, pts, cnt, node, dim, v):
    """Split leaf ``node`` at ``x[dim] = v``; children inherit values (geometry-only split)."""
    c = cnt[C_NODES]
    cnt[C_NODES] = c + 2
    for k in range(2):
        ch = c + k
        lo[ch, :] = lo[node, :]
        hi[ch, :] = hi[node, :]
        aniso[ch, :] = aniso[node, :]
        nfl[ch, :] = nfl[node, :]
        nin[ch, SPLIT] = -1
        nin[ch, LEFT] = -1
        nin[ch, PARENT] = node
        nin[ch, BAND] = nin[node, BAND]
        nin[ch, NSAMP] = 0
        nin[ch, VER] = 0
        nin[ch, NEW] = 1
        nin[ch, DEPTH] = nin[node, DEPTH] + 1
    hi[c, dim] = v
    lo[c + 1, dim] = v
    if nin[node, DEPTH] + 1 > cnt[C_MAXDEPTH]:
        cnt[C_MAXDEPTH] = nin[node, DEPTH] + 1
    for q in range(nin[node, NSAMP]):
        s = slots[node, q]
        ch = c + (1 if pts[s, dim] >= v else 0)
        slots[ch, nin[ch, NSAMP]] = s
        nin[ch, NSAMP] += 1
    nin[node, SPLIT] = dim
    nin[node, LEFT] = c
    nin[node, NSAMP] = 0
    nfl[node, SVAL] = v
    return c


@njit(cache=True)
def _split_median(lo, hi, aniso, nin, nfl, slots, pts, cnt, scale, node):
    """Median split along the longest dimension in the sampling metric; the next longest if
    the samples coincide there. Returns the first child, or -1 if no plane separates them."""
    d = lo.shape[1]
    n = nin[node, NSAMP]
    lens = (hi[node] - lo[node]) * scale
    vals = np.empty(n)
    for _ in range(d):
        dim = 0
        for j in range(1, d):
            if lens[j] > lens[dim]:
                dim = j
        if lens[dim] < 0.0:
            break
        for q in range(n):                       # insertion sort (n <= U + 1 is small)
            x = pts[slots[node, q], dim]
            i = q
            while i > 0 and vals[i - 1] > x:
                vals[i] = vals[i - 1]
                i -= 1
            vals[i] = x
        k = n // 2
        a = vals[k - 1]
        b = vals[k]
        v = 0.5 * (a + b)
        if a < v < b:
            return _do_split(lo, hi, aniso, nin, nfl, slots, pts, cnt, node, dim, v)
        lens[dim] = -1.0
    return -1


@njit(cache=True)
def _add_sample(lo, hi, aniso, nin, nfl, slots, pts, cnt, scale, node, s, cap, dirty):
    """Append sample ``s`` to leaf ``node``; split above ``cap``; record touched leaves."""
    slots[node, nin[node, NSAMP]] = s
    nin[node, NSAMP] += 1
    nd = cnt[C_DIRTY]
    if nin[node, NSAMP] > cap:
        c = _split_median(lo, hi, aniso, nin, nfl, slots, pts, cnt, scale, node)
        if c >= 0:
            dirty[nd] = c
            dirty[nd + 1] = c + 1
            cnt[C_DIRTY] = nd + 2
            return
    dirty[nd] = node
    cnt[C_DIRTY] = nd + 1


@njit(cache=True)
def insert_points(lo, hi, aniso, nin, nfl, slots, pts, cnt, scale, cap, first, count, dirty):
    """Insert stored samples ``first .. first+count`` into their leaves (splitting)."""
    for s in range(first, first + count):
        node = _descend(nin, nfl, pts[s], 0)
        cnt[C_DIRTY] = 0   # callers recompute every leaf after a bulk insert
        _add_sample(lo, hi, aniso, nin, nfl, slots, pts, cnt, scale, node, s, cap, dirty)
    cnt[C_DIRTY] = 0


@njit(cache=True)
def split_at(lo, hi, aniso, nin, nfl, slots, pts, cnt, node, dim, v):
    """Split leaf ``node`` at the plane ``x[dim] = v`` (a subspace face)."""
    return _do_split(lo, hi, aniso, nin, nfl, slots, pts, cnt, node, dim, v)


@njit(cache=True)
def _min_dist(lo, hi, nin, nfl, slots, pts, scale, cand, r, u, c_aniso, stop, stack):
    """Smallest (anisotropic) metric distance from ``cand`` to a stored sample, searched only
    within ``r`` (``r`` if none is closer); returns early below ``stop``."""
    d = pts.shape[1]
    best = r
    # the stretched metric shortens distances along u by up to 1 / s = sqrt(1 - c_aniso):
    # boxes are pruned with the Euclidean radius r * s
    r2 = r * r / (1.0 - c_aniso) if c_aniso < 1.0 else math.inf
    top = 0
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        gap = 0.0
        for j in range(d):
            if cand[j] < lo[node, j]:
                g = (lo[node, j] - cand[j]) * scale[j]
                gap += g * g
            elif cand[j] > hi[node, j]:
                g = (cand[j] - hi[node, j]) * scale[j]
                gap += g * g
        if gap >= r2:
            continue
        if nin[node, SPLIT] >= 0:
            if top + 2 > stack.shape[0]:
                continue
            stack[top] = nin[node, LEFT]
            stack[top + 1] = nin[node, LEFT] + 1
            top += 2
            continue
        for q in range(nin[node, NSAMP]):
            s = slots[node, q]
            d2 = 0.0
            proj = 0.0
            for j in range(d):
                e = (pts[s, j] - cand[j]) * scale[j]
                d2 += e * e
                proj += e * u[j]
            if c_aniso > 0.0:
                d2 -= c_aniso * proj * proj     # §5.3: closer along the anisotropic vector
            if d2 < best * best:
                best = math.sqrt(max(d2, 0.0))
                if best < stop:
                    return best
    return best


@njit(cache=True)
def _dart(lo, hi, aniso, nin, nfl, slots, pts, cnt, scale, prm, blo, bhi, r, aniso_vec,
          state, cand, best, u, stack):
    """Throw one dart into the box ``blo..bhi`` with radius ``r`` (eq. 2-4); the best of
    ``tries`` candidates when all fail. Returns (passed, c_aniso); ``u`` holds the unit
    anisotropic direction (the metric is ``|e|^2 - c_aniso (e . u)^2``)."""
    d = pts.shape[1]
    anorm = 0.0
    for j in range(d):
        anorm += aniso_vec[j] * aniso_vec[j]
    anorm = math.sqrt(anorm)
    c_aniso = 0.0
    if prm[P_ANISO] > 0.0 and anorm > 0.0:
        s = min(1.0 + prm[P_ANISO] * anorm, prm[P_MAXSTRETCH])
        c_aniso = 1.0 - 1.0 / (s * s)
        for j in range(d):
            u[j] = aniso_vec[j] / anorm
    else:
        for j in range(d):
            u[j] = 0.0
    bestd = -1.0
    tries = int(prm[P_TRIES])
    for _ in range(max(tries, 1)):
        for j in range(d):
            x = blo[j] + _rand(state) * (bhi[j] - blo[j])
            if x >= bhi[j]:                      # rounding: stay inside [lo, hi)
                x = blo[j] + 0.5 * (bhi[j] - blo[j])
            cand[j] = x
        dm = _min_dist(lo, hi, nin, nfl, slots, pts, scale, cand, r, u, c_aniso,
                       max(bestd, 0.0), stack)
        if dm >= r:
            return True, c_aniso
        cnt[C_REJECT] += 1
        if dm > bestd:
            bestd = dm
            best[:] = cand[:]
    cand[:] = best[:]
    cnt[C_FALLBACK] += 1
    return False, c_aniso


@njit(cache=True)
def _log_metric_volume(lo, hi, scale, node):
    v = 0.0
    for j in range(lo.shape[1]):
        v += math.log((hi[node, j] - lo[node, j]) * scale[j])
    return v


@njit(cache=True)
def throw_darts(lo, hi, aniso, nin, nfl, slots, pts, kind, cnt, hkey, hvol, hnode, hver,
                scale, prm, nb, seed, out_idx, rec, dirty):
    """One round of §5 with batch size ``nb``: returns the number of darts thrown; their
    sample indices are ``out_idx[:k]``, the touched leaves ``dirty[:cnt[C_DIRTY]]``, and
    ``rec[k] = (fallback, r, c_aniso, u...)`` records each dart's Poisson test."""
    d = pts.shape[1]
    state = np.empty(1, np.uint64)
    state[0] = np.uint64(seed)
    cand = np.empty(d)
    best = np.empty(d)
    u = np.empty(d)
    stack = np.empty(STACK, np.int64)
    cap = int(prm[P_U])
    cnt[C_DIRTY] = 0
    k = 0
    while k < nb and cnt[C_HEAP] > 0:
        node, ver = _heap_pop(hkey, hvol, hnode, hver, cnt)
        if nin[node, SPLIT] >= 0 or nin[node, VER] != ver or nin[node, BAND] != 0:
            continue                                     # lazy invalidation
        logvol = _log_metric_volume(lo, hi, scale, node)
        r = math.exp(log_poisson_radius(logvol, d, prm[P_U], prm[P_RHO]))   # eq. 2-4
        ok, c_aniso = _dart(lo, hi, aniso, nin, nfl, slots, pts, cnt, scale, prm, lo[node],
                            hi[node], r, aniso[node], state, cand, best, u, stack)
        s = cnt[C_SAMPLES]
        cnt[C_SAMPLES] = s + 1
        pts[s, :] = cand[:]
        kind[s] = PENDING
        rec[k, 0] = 0.0 if ok else 1.0
        rec[k, 1] = r
        rec[k, 2] = c_aniso
        rec[k, 3:] = u[:]
        out_idx[k] = s
        _add_sample(lo, hi, aniso, nin, nfl, slots, pts, cnt, scale, node, s, cap, dirty)
        k += 1
    return k


@njit(cache=True)
def fill_band(lo, hi, aniso, nin, nfl, slots, pts, kind, cnt, scale, prm, boxes_lo, boxes_hi,
              cum_vol, n_fake, r, seed, dirty):
    """§5.4: ``n_fake`` location-only samples in the band boxes (chosen by volume), each a
    Poisson dart of radius ``r`` (the subspace's expected final spacing)."""
    d = pts.shape[1]
    state = np.empty(1, np.uint64)
    state[0] = np.uint64(seed)
    cand = np.empty(d)
    best = np.empty(d)
    u = np.empty(d)
    zero = np.zeros(d)
    stack = np.empty(STACK, np.int64)
    cap = int(prm[P_U])
    total = cum_vol[-1]
    for _ in range(n_fake):
        x = _rand(state) * total
        b = 0
        while b < cum_vol.shape[0] - 1 and cum_vol[b] <= x:
            b += 1
        _dart(lo, hi, aniso, nin, nfl, slots, pts, cnt, scale, prm, boxes_lo[b], boxes_hi[b],
              r, zero, state, cand, best, u, stack)
        s = cnt[C_SAMPLES]
        cnt[C_SAMPLES] = s + 1
        pts[s, :] = cand[:]
        kind[s] = LOCATION
        node = _descend(nin, nfl, cand, 0)
        cnt[C_DIRTY] = 0
        _add_sample(lo, hi, aniso, nin, nfl, slots, pts, cnt, scale, node, s, cap, dirty)
    cnt[C_DIRTY] = 0


@njit(cache=True)
def _update_leaf(lo, hi, aniso, nin, nfl, slots, lum, kind, aux, scale, prm, node):
    """eq. 5-8 of one leaf from its real samples; anisotropic vector of a new leaf (§5.3)."""
    d = lo.shape[1]
    nr = 0
    tot = 0.0
    ndep = 0
    dsum = 0.0
    vx = 0.0
    vy = 0.0
    vz = 0.0
    for q in range(nin[node, NSAMP]):
        s = slots[node, q]
        if kind[s] != REAL:
            continue
        nr += 1
        tot += lum[s]
        if math.isfinite(aux[s, 0]):
            ndep += 1
            dsum += aux[s, 0]
            vx += abs(aux[s, 1])
            vy += abs(aux[s, 2])
            vz += aux[s, 3]
    logvol = 0.0
    for j in range(d):
        logvol += math.log(hi[node, j] - lo[node, j])
    vol = math.exp(logvol)
    p = nin[node, PARENT]
    parent_ideal = nfl[p, IDEAL] if p >= 0 else math.nan
    if nr == 0:
        nfl[node, ERR] = 0.0
        nfl[node, MEAN] = 0.0
        nfl[node, IDEAL] = parent_ideal
        nfl[node, FX] = 1.0
        nin[node, NEW] = 0
        return 0.0, vol
    mean = tot / nr
    alpha = 1.0
    if prm[P_BLEND] > 0.0:
        alpha = alpha_f(math.exp(logvol + prm[P_LOGPX]), prm[P_FS], prm[P_DELTA],
                        prm[P_LOGMODE] > 0.0)
    ideal = ideal_value(mean, parent_ideal, alpha)                           # eq. 6
    fx = 1.0
    if ndep > 0 and (prm[P_FDEP] > 0.0 or prm[P_FMOT] > 0.0):
        dis = dsum / ndep
        fdn = 0.0
        fmn = 0.0
        if prm[P_FDEP] > 0.0:
            fdn = f_dep(dis, prm[P_FOCAL], prm[P_C1], prm[P_LENS], prm[P_COCMIN])   # eq. 7
        if prm[P_FMOT] > 0.0:
            tdim = int(prm[P_TDIM])
            t_len = hi[node, tdim] - lo[node, tdim] if tdim >= 0 else 0.0
            fmn = f_mot(vx / ndep, vy / ndep, vz / ndep, t_len, dis, prm[P_FOCAL],
                        prm[P_C1], prm[P_LENS], prm[P_COCMIN])                      # eq. 8
        fx = f_x(fdn, fmn, prm[P_FSTR])
    dev = 0.0
    for q in range(nin[node, NSAMP]):
        s = slots[node, q]
        if kind[s] == REAL:
            dev += abs(lum[s] - ideal) / (abs(ideal) + prm[P_EPS0])
    err = vol / nr * dev * fx                                                # eq. 5
    if nin[node, NEW] != 0 and p >= 0 and prm[P_ANISO] > 0.0:
        ep = nfl[p, ERR]
        length = min(abs(err - ep) / ep, 1.0) if ep > 0.0 else 0.0
        sign = 1.0 if err > ep else -1.0
        norm = 0.0
        for j in range(d):
            e = 0.5 * ((lo[node, j] + hi[node, j]) - (lo[p, j] + hi[p, j])) * scale[j]
            norm += e * e
        norm = math.sqrt(norm)
        a2 = 0.0
        for j in range(d):
            e = 0.5 * ((lo[node, j] + hi[node, j]) - (lo[p, j] + hi[p, j])) * scale[j]
            aniso[node, j] = aniso[p, j] + (sign * length * e / norm if norm > 0.0 else 0.0)
            a2 += aniso[node, j] * aniso[node, j]
        a_cap = prm[P_MAXSTRETCH]
        if a2 > a_cap * a_cap:
            f = a_cap / math.sqrt(a2)
            for j in range(d):
                aniso[node, j] *= f
    nin[node, NEW] = 0
    nfl[node, MEAN] = mean
    nfl[node, IDEAL] = ideal
    nfl[node, ERR] = err
    nfl[node, FX] = fx
    return err, vol


@njit(cache=True)
def update_leaves(lo, hi, aniso, nin, nfl, slots, lum, kind, aux, cnt, hkey, hvol, hnode,
                  hver, scale, prm, new_idx, new_lum, new_aux, leaves):
    """Store a batch's values, then recompute and re-push every leaf in ``leaves``."""
    for i in range(new_idx.shape[0]):
        s = new_idx[i]
        lum[s] = new_lum[i]
        aux[s, :] = new_aux[i, :]
        kind[s] = REAL
    for q in range(leaves.shape[0]):
        node = leaves[q]
        if nin[node, SPLIT] >= 0 or nin[node, BAND] != 0:
            continue
        err, vol = _update_leaf(lo, hi, aniso, nin, nfl, slots, lum, kind, aux, scale, prm,
                                node)
        nin[node, VER] += 1
        _heap_push(hkey, hvol, hnode, hver, cnt, err, vol, node, nin[node, VER])


@njit(cache=True)
def final_split(lo, hi, aniso, nin, nfl, slots, pts, cnt, scale):
    """§6: split every inner leaf until it holds one sample (values copied to children)."""
    stack = np.empty(cnt[C_NODES] + pts.shape[0] + 64, np.int64)   # >= the leaf count
    top = 0
    for node in range(cnt[C_NODES]):
        if nin[node, SPLIT] < 0 and nin[node, BAND] == 0 and nin[node, NSAMP] > 1:
            stack[top] = node
            top += 1
    while top > 0:
        top -= 1
        node = stack[top]
        c = _split_median(lo, hi, aniso, nin, nfl, slots, pts, cnt, scale, node)
        if c < 0:
            continue
        for ch in (c, c + 1):
            nin[ch, NEW] = 0
            if nin[ch, NSAMP] > 1:
                stack[top] = ch
                top += 1


@njit(cache=True)
def accumulate(lo, hi, leaves, value, err, box_lo, box_hi, width, height, y0, x0, vel, ts,
               tdim, shear_steps, ldim, lens_k, lens_s, lens_steps, out_rgb, out_w, out_err):
    """eq. 10: every leaf adds value x (its unit-cube volume inside each pixel column) x W H.

    §6.2 (after Lehtinen et al. 2011), both optional: with ``shear_steps > 0`` and a time
    dimension ``tdim``, a leaf is cut into slices along t and each slice is moved by
    ``vel * (t - t_sample)`` pixels (its motion path); with ``lens_steps > 0`` and lens
    dimensions ``ldim, ldim + 1``, it is cut into cells along (lens_u, lens_v) and each cell
    is moved by ``lens_k * (disk(u', v') - lens_s)`` pixels, ``disk`` the concentric map,
    ``u', v'`` the cell centre, ``lens_s`` the sample's own disk point and ``lens_k`` the
    leaf's circle-of-confusion coefficients (x, y) in pixels (its circle of confusion). The
    pieces' volumes sum to the leaf's: the leaf keeps its total weight.
    """
    h, w = out_w.shape
    d = lo.shape[1]
    wh = float(width) * float(height)
    for q in range(leaves.shape[0]):
        node = leaves[q]
        rest = 1.0
        for j in range(2, d):
            a = max(lo[node, j], box_lo[j])
            b = min(hi[node, j], box_hi[j])
            rest *= max(b - a, 0.0)
        ax = max(lo[node, 0], box_lo[0])
        bx = min(hi[node, 0], box_hi[0])
        ay = max(lo[node, 1], box_lo[1])
        by = min(hi[node, 1], box_hi[1])
        if rest <= 0.0 or bx <= ax or by <= ay:
            continue
        nsl = 1
        sx = 0.0
        sy = 0.0
        t0 = 0.0
        t1 = 0.0
        if shear_steps > 0 and tdim >= 0:
            t0 = max(lo[node, tdim], box_lo[tdim])
            t1 = min(hi[node, tdim], box_hi[tdim])
            sx = vel[q, 0] / width
            sy = vel[q, 1] / height
            moved = (abs(vel[q, 0]) + abs(vel[q, 1])) * (t1 - t0)
            nsl = min(shear_steps, 1 + int(2.0 * moved))
        nlu = 1
        nlv = 1
        u0 = 0.0
        u1 = 0.0
        v0 = 0.0
        v1 = 0.0
        if lens_steps > 0 and ldim >= 0:
            u0 = max(lo[node, ldim], box_lo[ldim])
            u1 = min(hi[node, ldim], box_hi[ldim])
            v0 = max(lo[node, ldim + 1], box_lo[ldim + 1])
            v1 = min(hi[node, ldim + 1], box_hi[ldim + 1])
            # the concentric map moves a disk point by at most ~pi per unit of u or v
            kk = abs(lens_k[q, 0]) + abs(lens_k[q, 1])
            nlu = min(lens_steps, 1 + int(2.0 * math.pi * kk * (u1 - u0)))
            nlv = min(lens_steps, 1 + int(2.0 * math.pi * kk * (v1 - v0)))
        frac = rest / (nsl * nlu * nlv)
        for k in range(nsl):
            tx = 0.0
            ty = 0.0
            if shear_steps > 0 and tdim >= 0:
                tm = t0 + (k + 0.5) * (t1 - t0) / nsl
                tx = sx * (tm - ts[q])
                ty = sy * (tm - ts[q])
            for ku in range(nlu):
                for kv in range(nlv):
                    dx = tx
                    dy = ty
                    if lens_steps > 0 and ldim >= 0:
                        du, dv = concentric_disk(u0 + (ku + 0.5) * (u1 - u0) / nlu,
                                                 v0 + (kv + 0.5) * (v1 - v0) / nlv)
                        dx += lens_k[q, 0] * (du - lens_s[q, 0]) / width
                        dy += lens_k[q, 1] * (dv - lens_s[q, 1]) / height
                    _add_box(ax + dx, bx + dx, ay + dy, by + dy, value[q], err[q], frac,
                             width, height, wh, y0, x0, h, w, out_rgb, out_w, out_err)


@njit(cache=True)
def _add_box(cx0, cx1, cy0, cy1, val, err, frac, width, height, wh, y0, x0, h, w, out_rgb,
             out_w, out_err):
    """Add one (moved) piece of a leaf, of non-image volume ``frac``, to the pixels it
    overlaps (eq. 10)."""
    i0 = max(int(math.floor(cx0 * width)), x0)
    i1 = min(int(math.ceil(cx1 * width)), x0 + w)
    j0 = max(int(math.floor(cy0 * height)), y0)
    j1 = min(int(math.ceil(cy1 * height)), y0 + h)
    for jj in range(j0, j1):
        oy = min(cy1, (jj + 1) / height) - max(cy0, jj / height)
        if oy <= 0.0:
            continue
        for ii in range(i0, i1):
            ox = min(cx1, (ii + 1) / width) - max(cx0, ii / width)
            if ox <= 0.0:
                continue
            wgt = ox * oy * frac * wh
            out_w[jj - y0, ii - x0] += wgt
            for c in range(3):
                out_rgb[jj - y0, ii - x0, c] += val[c] * wgt
            out_err[jj - y0, ii - x0] += err * ox * oy * frac   # err: per volume

"""Compiled inner loops of the batched solvers and of the median merge (numba).

The solvers spend their arithmetic in one batched GEMM per iteration (BLAS); what remains
is per-patch bookkeeping over the ``d`` correlations (the homotopy's step lengths, ORMP's
scores) and small ``k x k`` / ``k x m`` updates of each patch's active set.  In numpy that
bookkeeping is a dozen passes over ``(B, d)`` temporaries per iteration and costs several
times the GEMM; here it is one fused pass per patch, parallel over patches.  The merge
decodes sparse codes and takes per-ray medians with a branch-free sorting network.

Conventions: kernels work in place on the caller's state arrays; ``error_model="numpy"``
(no Python division checks, so loops vectorise); ``fastmath`` only reassociates sums,
never comparisons (the median's ``nnan`` is safe: its inputs are checked finite).  Each
kernel is compiled on first use and cached on disk next to this file (or, when that is not
writable, in lfsim's cache folder: :func:`lfsim._paths.numba_cache`).  Every kernel has a numpy reference it is tested
against, directly or through the solver it serves (bit-identical codes for OMP / ORMP).
"""

from __future__ import annotations

import numpy as np

from ._paths import numba_cache

numba_cache()   # before numba reads its configuration

import numba  # noqa: E402
from numba import njit, prange  # noqa: E402

_INF = np.inf
#: reassociation for dot products and rank-1 updates only (never for comparisons)
_SUMS = {"reassoc", "contract"}


def one_thread(fn, *args):
    """``fn(*args)`` with the compiled loops of this thread single-threaded.

    For callers that already run one task per core (tiles in a thread pool): nested
    parallel loops would only oversubscribe the cores.  The setting is thread-local.
    """
    prev = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return fn(*args)
    finally:
        numba.set_num_threads(prev)


# ---------------------------------------------------------------------------------------
# homotopy (LARS-lasso)
# ---------------------------------------------------------------------------------------
@njit(cache=True, parallel=True, fastmath=_SUMS, error_model="numpy")
def lars_direction(act, Gi, idx, c, cols, nact, w, w_ok, u):
    """Equiangular direction of each active patch: ``w = G_S^-1 sign(c_S)``, ``u = A_S w``.

    ``w`` (B, kmax) is per patch and kept up to date by ``lars_join``; it is recomputed
    from ``Gi`` where ``w_ok`` is False (after a drop, and periodically).  ``u`` (b, m) is
    an output, row ``r`` for patch ``act[r]``.
    """
    m = cols.shape[2]
    for r in prange(act.shape[0]):
        g = act[r]
        k = nact[g]
        wr = w[g]
        if not w_ok[g]:
            sg = np.empty(k)
            for q in range(k):
                cq = c[g, idx[g, q]]
                sg[q] = 1.0 if cq > 0 else (-1.0 if cq < 0 else 0.0)
            wr[:] = 0.0
            for l in range(k):
                gl = Gi[g, l]
                s = 0.0
                for q in range(k):
                    s += gl[q] * sg[q]
                wr[l] = s
            w_ok[g] = True
        ur = u[r]
        ur[:] = 0.0
        for l in range(k):
            wl = wr[l]
            cl = cols[g, l]
            for i in range(m):
                ur[i] += wl * cl[i]


@njit(cache=True, parallel=True, error_model="numpy")
def lars_candidates(act, a, c, blocked, last_drop, lam_cur, T):
    """Step length at which each inactive atom would join, ``T`` (b, d) float32 (inf: never).

    Atom ``j`` of patch ``g`` joins when ``|c_j - gamma a_j| = C - gamma`` for the smallest
    ``gamma > 0``: ``(C - c_j) / (1 - a_j)`` or ``(C + c_j) / (1 + a_j)``.  Written
    compare-and-select so that it vectorises (the signs of ``c`` and ``a`` are
    unpredictable); the row minimum is then one SIMD ``argmin``.
    """
    d = a.shape[1]
    inf = np.float32(np.inf)
    eps = np.float32(1e-6)
    zero = np.float32(0.0)
    one = np.float32(1.0)
    for r in prange(act.shape[0]):
        g = act[r]
        Cf = np.float32(lam_cur[g])
        cr = c[g]
        ar = a[r]
        br = blocked[g]
        tr = T[r]
        for j in range(d):
            aj = ar[j]
            cj = cr[j]
            d1 = one - aj
            n1 = Cf - cj
            d2 = one + aj
            n2 = Cf + cj
            t1 = n1 / d1
            t2 = n2 / d2
            t1 = t1 if (d1 > eps) & (n1 > zero) else inf
            t2 = t2 if (d2 > eps) & (n2 > zero) else inf
            t = t1 if t1 < t2 else t2
            tr[j] = inf if br[j] else t
        if last_drop[g] >= 0:  # the atom just dropped may not rejoin at once
            tr[last_drop[g]] = inf


@njit(cache=True, parallel=True, error_model="numpy")
def lars_step(act, a, c, lam_cur, lam, x, w, nact, g_join, last_drop, event):
    """Move every active patch to its next event, in place.

    ``g_join`` is the smallest join step of each patch (inf: none).  The step ``gamma``
    goes to the first event - a join, an active coefficient crossing zero (drop), or
    ``lam`` reached (stop) - and moves ``x`` and the correlations ``c`` by it.  ``event``
    gets 0 stop, 1 drop, 2 join, 3 no event left; for drops ``last_drop`` (otherwise
    reset to -1) gets the slot that crosses zero (turned into the atom by ``lars_drop``).
    """
    d = a.shape[1]
    for r in prange(act.shape[0]):
        g = act[r]
        C = lam_cur[g]
        g_stop = C - lam
        best = np.float64(g_join[r])
        g_drop = _INF
        sbest = -1
        tiny = 1e-12 * max(C, 1e-30)
        for l in range(nact[g]):
            xl = x[g, l]
            wl = w[g, l]
            if xl != 0.0 and wl != 0.0:
                td = -xl / wl
                if td > tiny and td < g_drop:
                    g_drop = td
                    sbest = l
        gamma = min(g_stop, min(best, g_drop))
        if gamma < 0.0:
            gamma = 0.0
        for l in range(nact[g]):
            x[g, l] += gamma * w[g, l]
        gf = np.float32(gamma)
        cr = c[g]
        ar = a[r]
        for j in range(d):
            cr[j] -= gf * ar[j]
        lam_cur[g] = C - gamma
        last_drop[g] = -1
        if g_stop <= min(best, g_drop):
            event[r] = 0
        elif g_drop <= best:
            event[r] = 1
            last_drop[g] = sbest
        elif best < _INF:
            event[r] = 2
        else:
            event[r] = 3


@njit(cache=True, error_model="numpy")
def lars_drop(rows, idx, x, cols, Gi, nact, blocked, last_drop, w_ok):
    """Remove active slot ``last_drop[g]`` of each patch ``g`` in ``rows`` (swap with the
    last, Schur downdate); ``last_drop[g]`` becomes the dropped atom."""
    m = cols.shape[2]
    for i in range(rows.shape[0]):
        g = rows[i]
        s = last_drop[g]
        w_ok[g] = False
        last = nact[g] - 1
        j = idx[g, s]
        blocked[g, j] = False
        last_drop[g] = j
        if s != last:
            idx[g, s] = idx[g, last]
            x[g, s] = x[g, last]
            for q in range(m):
                cols[g, s, q] = cols[g, last, q]
            for q in range(last + 1):  # swap rows s and last, then columns
                t = Gi[g, s, q]
                Gi[g, s, q] = Gi[g, last, q]
                Gi[g, last, q] = t
            for q in range(last + 1):
                t = Gi[g, q, s]
                Gi[g, q, s] = Gi[g, q, last]
                Gi[g, q, last] = t
        gg = Gi[g, last, last]
        if abs(gg) < 1e-300:
            gg = 1e-300
        for p in range(last):
            fp = Gi[g, p, last] / gg
            for q in range(last):
                Gi[g, p, q] -= fp * Gi[g, q, last]
        for q in range(last + 1):
            Gi[g, last, q] = 0.0
            Gi[g, q, last] = 0.0
        idx[g, last] = -1
        x[g, last] = 0.0
        for q in range(m):
            cols[g, last, q] = 0.0
        nact[g] = last


@njit(cache=True, parallel=True, fastmath=_SUMS, error_model="numpy")
def lars_join(rows, atoms, newc, idx, x, cols, Gi, nact, blocked, done, kmax, c, w, w_ok):
    """Add atom ``atoms[i]`` (column ``newc[i]``) to patch ``rows[i]`` by a bordered inverse.

    An atom (numerically) dependent on the active set, or one arriving when the active set
    is full, stays blocked for the patch; a full active set also ends the patch's path.
    The direction ``w`` is bordered too: ``w' = [w - beta t, beta]`` with
    ``beta = (s - h^T w) / q``, ``s`` the new atom's sign (recomputed in full every 16 atoms).
    """
    m = cols.shape[2]
    for i in prange(rows.shape[0]):
        g = rows[i]
        k = nact[g]
        nc = newc[i]
        h = np.empty(k)
        for l in range(k):
            cl = cols[g, l]
            s = 0.0
            for q in range(m):
                s += np.float64(cl[q]) * nc[q]
            h[l] = s
        t = np.empty(k)
        for l in range(k):
            gl = Gi[g, l]
            s = 0.0
            for q in range(k):
                s += gl[q] * h[q]
            t[l] = s
        cn = 0.0
        for q in range(m):
            cn += np.float64(nc[q]) * nc[q]
        ht = 0.0
        for l in range(k):
            ht += h[l] * t[l]
        resid = cn - ht
        j = atoms[i]
        blocked[g, j] = True
        if resid < 1e-8 or k >= kmax:  # dependent on the active set, or the set is full
            if resid >= 1e-8:
                done[g] = True
            continue
        inv = 1.0 / resid
        wg = w[g]
        hw = 0.0
        for l in range(k):
            hw += h[l] * wg[l]
        cj = c[g, j]
        beta = ((1.0 if cj > 0 else (-1.0 if cj < 0 else 0.0)) - hw) * inv
        for l in range(k):
            wg[l] -= beta * t[l]
        wg[k] = beta
        if (k + 1) % 16 == 0:
            w_ok[g] = False
        for p in range(k):
            gp = Gi[g, p]
            tp = t[p] * inv
            for q in range(k):
                gp[q] += tp * t[q]
            gp[k] = -tp
            Gi[g, k, p] = -tp
        Gi[g, k, k] = inv
        idx[g, k] = j
        x[g, k] = 0.0
        cols[g, k, :] = nc
        nact[g] = k + 1


# ---------------------------------------------------------------------------------------
# greedy (OMP / ORMP) in residual form
# ---------------------------------------------------------------------------------------
@njit(cache=True, parallel=True, fastmath=_SUMS, error_model="numpy")
def omp_update(act, a, j, best, k, Q, Rt, z, idx, R, nsel, active, ynorm, thr, tol, q_out, z_out, ok, hbuf):
    """Add the picked atom ``j[r]`` (unit column ``a[r]``) to patch ``act[r]``, in place.

    Classical Gram-Schmidt against the patch's orthonormal basis ``Q[g, :k]`` - twice where
    the first pass cancelled (Kahan-Parlett: twice is enough) - then the new basis vector
    ``q``, its column of the triangular factor ``Rt``, its coefficient ``z = q^T r`` and
    the residual update ``r -= z q``.  A patch whose new column is dependent, or whose best
    correlation is negligible, or whose residual falls to ``tol``, stops (``active``).
    ``q_out``, ``z_out`` and ``ok`` (added or not) are returned for the ORMP update;
    ``hbuf`` (b, 2 K) is scratch.
    """
    m = a.shape[1]
    for r in prange(act.shape[0]):
        g = act[r]
        ar = a[r]
        h = hbuf[r, :k]
        h2 = hbuf[r, k:2 * k]
        v = q_out[r]
        v[:] = ar
        na = 0.0
        for i in range(m):
            na += ar[i] * ar[i]
        na = np.sqrt(na)
        for l in range(k):
            s = 0.0
            ql = Q[g, l]
            for i in range(m):
                s += ql[i] * ar[i]
            h[l] = s
        for l in range(k):
            hl = h[l]
            ql = Q[g, l]
            for i in range(m):
                v[i] -= hl * ql[i]
        nv = 0.0
        for i in range(m):
            nv += v[i] * v[i]
        nv = np.sqrt(nv)
        if k > 0 and nv < 0.7 * na:
            for l in range(k):
                s = 0.0
                ql = Q[g, l]
                for i in range(m):
                    s += ql[i] * v[i]
                h2[l] = s
            for l in range(k):
                ql = Q[g, l]
                for i in range(m):
                    v[i] -= h2[l] * ql[i]
                h[l] += h2[l]
            nv = 0.0
            for i in range(m):
                nv += v[i] * v[i]
            nv = np.sqrt(nv)
        if not (nv > 1e-6 and best[r] > thr * ynorm[g]):
            active[g] = False
            ok[r] = False
            continue
        ok[r] = True
        qk = Q[g, k]
        rg = R[g]
        zk = 0.0
        for i in range(m):
            qk[i] = v[i] / nv
            zk += qk[i] * rg[i]
        rn = 0.0
        for i in range(m):
            rg[i] -= zk * qk[i]
            rn += rg[i] * rg[i]
            v[i] = qk[i]
        for l in range(k):
            Rt[g, l, k] = h[l]
        Rt[g, k, k] = nv
        z[g, k] = zk
        z_out[r] = zk
        idx[g, k] = j[r]
        nsel[g] += 1
        if tol > 0 and np.sqrt(rn) <= tol:
            active[g] = False


@njit(cache=True, parallel=True, error_model="numpy")
def ormp_downdate(rows, qA, zk, j, C, pn, S, update):
    """ORMP state of patch ``rows[r]`` after adding ``q``, and its pick scores, in one pass.

    With ``update``: ``c -= z q^T A``, ``||P_perp a||^2 -= (q^T a)^2`` and the chosen atom
    ``j[r]``'s projected norm set to 0.  Then (also without ``update``: the initial
    scores) ``S = c^2 / ||P_perp a||^2``, 0 where the projected norm vanishes.  ``qA``,
    ``zk`` and ``j`` need a row per entry of ``rows`` either way (unused without update).
    """
    d = C.shape[1]
    lim = np.float32(1e-6)
    zero = np.float32(0.0)
    for r in prange(rows.shape[0]):
        g = rows[r]
        cg = C[g]
        pg = pn[g]
        sg = S[g]
        qr = qA[r]
        z = np.float32(zk[r])
        jr = j[r]
        for q in range(d):  # (the loop-invariant branch is hoisted by the compiler)
            c = cg[q]
            p = pg[q]
            if update:
                c = c - z * qr[q]
                p = p - qr[q] * qr[q] if q != jr else zero
                cg[q] = c
                pg[q] = p
            sc = c * c / p
            sg[q] = sc if p > lim else zero


# ---------------------------------------------------------------------------------------
# merging patch estimates
# ---------------------------------------------------------------------------------------
@njit(cache=True, parallel=True, fastmath=_SUMS, error_model="numpy")
def csr_rows_dot(indptr, indices, data, DT, r0, out):
    """``out[b] = sum_k data[k] DT[indices[k]]`` over the entries of CSR row ``r0 + b``."""
    n = DT.shape[1]
    for b in prange(out.shape[0]):
        o = out[b]
        o[:] = 0.0
        for k in range(indptr[r0 + b], indptr[r0 + b + 1]):
            v = data[k]
            row = DT[indices[k]]
            for q in range(n):
                o[q] += v * row[q]


def sorting_network(n: int) -> np.ndarray:
    """Compare-exchange pairs (k, 2) of Batcher's odd-even merge sort of ``n = 2^q`` keys.

    Applied in order (``a[i], a[j] = min, max``) the pairs sort any input; a median merge
    applies them to all views of a pixel at once, branch-free and vectorised, where a
    selection algorithm would mispredict a branch on every comparison.
    """
    if n < 1 or n & (n - 1):
        raise ValueError(f"sorting network size must be a power of two, got {n}")
    pairs = []
    p = 1
    while p < n:
        k = p
        while k >= 1:
            for j in range(k % p, n - k, 2 * k):
                for i in range(min(k, n - j - k)):
                    if (i + j) // (2 * p) == (i + j + k) // (2 * p):
                        pairs.append((i + j, i + j + k))
            k //= 2
        p *= 2
    return np.asarray(pairs, np.int64).reshape(-1, 2)


@njit(cache=True, parallel=True)
def scatter_row(P, xs, j_lo, dst):
    """Estimates of one grid row, (nx, p, p, VU), into pixel order ``dst`` (p, W, c, VU).

    ``dst[dy, x, s]`` is the estimate of the ``s``-th window covering column ``x``, so the
    merge reads each pixel's estimates contiguously.
    """
    nx, p = P.shape[0], P.shape[1]
    for dy in prange(p):
        for j in range(nx):
            for dx in range(p):
                x = xs[j] + dx
                dst[dy, x, j - j_lo[x], :] = P[j, dy, dx, :]


@njit(cache=True, parallel=True, error_model="numpy", fastmath={"nnan", "nsz"})
def median_band(ring, i_lo, i_hi, ys, j_lo, j_hi, r0, net, n_net, out):
    """Per-ray median of the patch estimates covering output rows ``r0 .. r0 + h``.

    ``ring[i % len(ring)]`` (p, W, c, VU) holds the estimates of grid row ``i`` in pixel
    order (:func:`scatter_row`); ``i_lo[y]..i_hi[y]`` are the grid rows covering image row
    ``y`` and ``j_lo[x]..j_hi[x]`` the windows covering column ``x`` (inclusive).  ``net``
    is a :func:`sorting_network` of ``n_net`` >= the largest count.  ``out`` (h, W, VU)
    gets the median (mean of the two middle values for an even count).
    """
    h, W, VU = out.shape
    VP = (VU + 15) // 16 * 16  # whole SIMD registers per compare-exchange
    nring = ring.shape[0]
    inf = np.float32(np.inf)
    for t in prange(h * W):
        y = r0 + t // W
        x = t % W
        cx = j_hi[x] - j_lo[x] + 1
        c = (i_hi[y] - i_lo[y] + 1) * cx
        v = np.full((n_net, VP), inf, np.float32)
        n = 0
        for i in range(i_lo[y], i_hi[y] + 1):
            src = ring[i % nring, y - ys[i], x]
            for s in range(cx):
                v[n, :VU] = src[s]
                n += 1
        for q in range(net.shape[0]):
            i0 = net[q, 0]
            i1 = net[q, 1]
            for a in range(VP):
                x0 = v[i0, a]
                x1 = v[i1, a]
                v[i0, a] = min(x0, x1)
                v[i1, a] = max(x0, x1)
        k0 = (c - 1) // 2
        k1 = c // 2
        for a in range(VU):
            out[t // W, x, a] = np.float32(0.5) * (v[k0, a] + v[k1, a])


@njit(cache=True, nogil=True, fastmath=_SUMS, error_model="numpy")
def scale_evidence(q, half_logdet, e, cond, rows):
    """The scale mixture of a Gaussian's evidence, fused: for key ``k`` and item row ``r``,
    ``ld[s] = -q[k, r, s] / 2 - half_logdet[k, s]``, ``e[k, r] = log sum_s exp(ld[s])`` and,
    where ``rows[k, r] >= 0``, ``cond[rows[k, r], s] = ld[s] - e[k, r]`` (the conditional log
    posterior of the scales).  ``q`` (K, R, nS) holds ``sum_m z_m^2 / v_ms`` (one product).
    Releases the GIL: callers run one class per thread."""
    K, R, nS = q.shape
    buf = np.empty(nS, q.dtype)
    half = q.dtype.type(0.5)
    cut = q.dtype.type(-30.0)
    for k in range(K):
        for r in range(R):
            mx = q.dtype.type(-np.inf)
            for s in range(nS):
                v = -half * q[k, r, s] - half_logdet[k, s]
                buf[s] = v
                mx = max(mx, v)
            acc = q.dtype.type(0.0)
            for s in range(nS):
                d = buf[s] - mx
                if d > cut:  # below, exp(d) < 1e-13 of the largest term: nothing in float32 or float64
                    acc += np.exp(d)
            lse = mx + np.log(acc)
            e[k, r] = lse
            j = rows[k, r]
            if j >= 0:
                for s in range(nS):
                    cond[j, s] = buf[s] - lse

"""Compiled inner loops shared by the estimators (numba; no scipy, so small dense algebra by hand).

Conventions: points are flat float64 arrays (2N,) ordered x1, y1, x2, y2, ...; a motion model is
its monomial basis (6, 2, k): a point's two regressor rows are sum_m mono_m(x, y) * basis[m] with
mono = (1, x, y, x^2, x*y, y^2) (see models.py). Every function writes into caller-owned scratch
so the per-sub-step loop allocates nothing.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def regressor_into(basis: np.ndarray, pts: np.ndarray, phi: np.ndarray) -> None:
    """phi (2N, k) <- the model regressor at the flat points."""
    k = basis.shape[2]
    for i in range(pts.shape[0] // 2):
        x = pts[2 * i]
        y = pts[2 * i + 1]
        xx, xy, yy = x * x, x * y, y * y
        for r in range(2):
            for c in range(k):
                phi[2 * i + r, c] = (basis[0, r, c] + x * basis[1, r, c] + y * basis[2, r, c]
                                     + xx * basis[3, r, c] + xy * basis[4, r, c] + yy * basis[5, r, c])


@njit(cache=True)
def spd_inverse(a: np.ndarray, inv: np.ndarray) -> bool:
    """inv <- a^-1 for symmetric positive definite a by Cholesky; a's lower triangle is destroyed.

    Returns False (inv untouched) when a is not numerically positive definite (or holds NaN).
    The factor's diagonal is kept as reciprocals: multiplications instead of divisions.
    """
    k = a.shape[0]
    for j in range(k):
        d = a[j, j]
        for p in range(j):
            d -= a[j, p] * a[j, p]
        if not d > 0.0:
            return False
        r = 1.0 / np.sqrt(d)
        a[j, j] = r
        for i in range(j + 1, k):
            e = a[i, j]
            for p in range(j):
                e -= a[i, p] * a[j, p]
            a[i, j] = e * r
    for c in range(k):  # solve L L^T x = e_c, one column at a time
        for i in range(k):
            e = 1.0 if i == c else 0.0
            for p in range(i):
                e -= a[i, p] * inv[p, c]
            inv[i, c] = e * a[i, i]
        for i in range(k - 1, -1, -1):
            e = inv[i, c]
            for p in range(i + 1, k):
                e -= a[p, i] * inv[p, c]
            inv[i, c] = e * a[i, i]
    return True


@njit(cache=True)
def lstsq_into(phi: np.ndarray, u: np.ndarray, cond_max: float, theta: np.ndarray,
               g: np.ndarray, ginv: np.ndarray, s: np.ndarray) -> float:
    """Least squares phi theta = u; returns the condition estimate, writes theta only if <= cond_max.

    The estimate is sqrt(cond_1) of the column-equilibrated normal matrix, i.e. the condition
    number of the regressor with its columns scaled to unit norm (within a factor sqrt(k) of the
    2-norm one). Equilibration makes it independent of the parameters' units (rad/s vs px/s), so
    it measures the point geometry, as the thesis's det(Phi^T Phi) (4.24) does. inf = singular.
    """
    rows, k = phi.shape
    for a in range(k):
        for b in range(a, k):
            acc = 0.0
            for r in range(rows):
                acc += phi[r, a] * phi[r, b]
            g[a, b] = acc
            g[b, a] = acc
    for a in range(k):
        if not g[a, a] > 0.0:
            return np.inf
        s[a] = 1.0 / np.sqrt(g[a, a])
    norm = 0.0
    for b in range(k):
        col = 0.0
        for a in range(k):
            g[a, b] *= s[a] * s[b]
            col += abs(g[a, b])
        norm = max(norm, col)
    if not spd_inverse(g, ginv):
        return np.inf
    inv_norm = 0.0
    for b in range(k):
        col = 0.0
        for a in range(k):
            col += abs(ginv[a, b])
        inv_norm = max(inv_norm, col)
    cond = np.sqrt(norm * inv_norm)
    if not cond <= cond_max:
        return cond
    for a in range(k):  # g's upper triangle is spare now: g[0] <- s * phi^T u
        acc = 0.0
        for r in range(rows):
            acc += phi[r, a] * u[r]
        g[0, a] = s[a] * acc
    for a in range(k):
        acc = 0.0
        for b in range(k):
            acc += ginv[a, b] * g[0, b]
        theta[a] = s[a] * acc
    return cond


@njit(cache=True)
def observer_frame(meas: np.ndarray, meas_prev: np.ndarray, ramp: bool, h: float, n_sub: int,
                   basis: np.ndarray, twisting: bool, g1: float, g2: float, tau_c: float, tau_p: float,
                   wn: float, zeta: float, cond_max: float, boxcar: bool,
                   z: np.ndarray, v: np.ndarray, xhat: np.ndarray, w: np.ndarray, u_prev: np.ndarray,
                   ueq: np.ndarray, theta: np.ndarray, theta_f: np.ndarray, out: np.ndarray,
                   phi: np.ndarray, g: np.ndarray, ginv: np.ndarray, s: np.ndarray,
                   t_prev: np.ndarray) -> tuple[float, int]:
    """One frame period of the thesis observer: n_sub sub-steps of length h, all points at once.

    Per sub-step and coordinate (appendix A order): interpolator wn^2/(s^2+2 zeta wn s+wn^2) driven
    by the frame's measurement (backward Euler on (z, dz/dt); identical to the appendix's
    two-step recursion at constant h, and still right when a dropped frame lengthens h);
    sigma = z - xhat; control u = g1 sgn(sigma) + g2 sigma (first order: g1 = M, g2 = D) or
    u = g1 sqrt|sigma| sgn(sigma) + w, dw/dt = g2 sgn(sigma) (super-twisting); trapezoidal
    observer xhat += h (u + u_prev)/2; Tustin low-pass tau_c gives u_eq. Then the least squares
    u_eq = Phi(z) theta and a Tustin low-pass tau_p on theta; both are held on an ill-conditioned
    sub-step. With ramp, the interpolator's input goes linearly from meas_prev to meas over the
    frame instead of jumping to meas.
    out <- theta_f after the frame, or its mean over the frame's sub-steps if boxcar.
    Returns (max |sigma| over the frame, number of ill-conditioned sub-steps).
    """
    n2 = z.shape[0]
    k = theta.shape[0]
    den = 1.0 + 2.0 * h * zeta * wn + h * h * wn * wn
    hw2 = h * wn * wn
    ac = h / tau_c if tau_c > 0.0 else 0.0
    ap = h / tau_p if tau_p > 0.0 else 0.0
    sigma_max = 0.0
    n_ill = 0
    for a in range(k):
        out[a] = 0.0
    for i in range(n_sub):
        frac = (i + 1.0) / n_sub
        for j in range(n2):
            m = meas_prev[j] + frac * (meas[j] - meas_prev[j]) if ramp else meas[j]
            v[j] = (v[j] + hw2 * (m - z[j])) / den
            z[j] += h * v[j]
            sig = z[j] - xhat[j]
            sgn = 1.0 if sig > 0.0 else (-1.0 if sig < 0.0 else 0.0)
            if twisting:
                u = g1 * np.sqrt(abs(sig)) * sgn + w[j]
                w[j] += h * g2 * sgn
            else:
                u = g1 * sgn + g2 * sig
            xhat[j] += 0.5 * h * (u + u_prev[j])
            if tau_c > 0.0:
                ueq[j] = (ac * (u + u_prev[j]) + (2.0 - ac) * ueq[j]) / (2.0 + ac)
            else:
                ueq[j] = u
            u_prev[j] = u
            sigma_max = max(sigma_max, abs(sig))
        for a in range(k):
            t_prev[a] = theta[a]
        regressor_into(basis, z, phi)
        if lstsq_into(phi, ueq, cond_max, theta, g, ginv, s) <= cond_max:
            for a in range(k):
                if tau_p > 0.0:
                    theta_f[a] = (ap * (theta[a] + t_prev[a]) + (2.0 - ap) * theta_f[a]) / (2.0 + ap)
                else:
                    theta_f[a] = theta[a]
        else:
            n_ill += 1  # theta and theta_f held
        if boxcar:
            for a in range(k):
                out[a] += theta_f[a] / n_sub
    if not boxcar:
        for a in range(k):
            out[a] = theta_f[a]
    return sigma_max, n_ill


@njit(cache=True)
def _flow(basis: np.ndarray, x: np.ndarray, n2: int, dx: np.ndarray, jac: np.ndarray,
          phi: np.ndarray) -> None:
    """dx <- d/dt [points; theta] = [Phi(points) theta; 0] and jac <- its Jacobian."""
    k = basis.shape[2]
    n = n2 + k
    regressor_into(basis, x[:n2], phi)
    for i in range(n):
        dx[i] = 0.0
        for j in range(n):
            jac[i, j] = 0.0
    for i in range(n2 // 2):
        px = x[2 * i]
        py = x[2 * i + 1]
        for r in range(2):
            row = 2 * i + r
            for c in range(k):
                th = x[n2 + c]
                dx[row] += phi[row, c] * th
                jac[row, n2 + c] = phi[row, c]
                jac[row, 2 * i] += (basis[1, r, c] + 2.0 * px * basis[3, r, c] + py * basis[4, r, c]) * th
                jac[row, 2 * i + 1] += (basis[2, r, c] + px * basis[4, r, c] + 2.0 * py * basis[5, r, c]) * th


@njit(cache=True)
def _matmul_into(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    for i in range(a.shape[0]):
        for j in range(b.shape[1]):
            acc = 0.0
            for m in range(a.shape[1]):
                acc += a[i, m] * b[m, j]
            out[i, j] = acc


@njit(cache=True)
def ekf_frame(x: np.ndarray, p: np.ndarray, meas: np.ndarray, dt: float, n_sub: int,
              basis: np.ndarray, q: float, q_points: float, r: float) -> None:
    """Extended Kalman filter step on the motion model, in place on state x = [points; theta], p.

    Predict: RK4 over dt in n_sub steps on the state and its transition matrix F (variational
    equation dF/dt = J F); P <- F P F^T + dt diag(q_points, ..., q, ...) (random-walk params).
    Update with the measured points (H = [I 0], R = r I).
    """
    n2 = meas.shape[0]
    k = basis.shape[2]
    n = n2 + k
    h = dt / n_sub
    f = np.eye(n)
    kx = np.zeros((4, n))
    kf = np.zeros((4, n, n))
    xs = np.empty(n)
    fs = np.empty((n, n))
    jac = np.empty((n, n))
    phi = np.empty((n2, k))
    frac = (0.0, 0.5, 0.5, 1.0)
    weight = (1.0, 2.0, 2.0, 1.0)
    for _ in range(n_sub):
        for st in range(4):
            prev = max(st - 1, 0)  # stage 0 uses frac 0: the value of kx[0] does not matter
            for i in range(n):
                xs[i] = x[i] + frac[st] * h * kx[prev, i]
                for j in range(n):
                    fs[i, j] = f[i, j] + frac[st] * h * kf[prev, i, j]
            _flow(basis, xs, n2, kx[st], jac, phi)
            _matmul_into(jac, fs, kf[st])
        for st in range(4):
            c = h / 6.0 * weight[st]
            for i in range(n):
                x[i] += c * kx[st, i]
                for j in range(n):
                    f[i, j] += c * kf[st, i, j]
    fp = np.empty((n, n))
    _matmul_into(f, p, fp)
    _matmul_into(fp, f.T, p)
    for i in range(n):
        p[i, i] += dt * (q_points if i < n2 else q)
    sm = p[:n2, :n2].copy()
    for i in range(n2):
        sm[i, i] += r
    sinv = np.empty((n2, n2))
    if not spd_inverse(sm, sinv):
        return
    gain = np.empty((n, n2))
    _matmul_into(p[:, :n2], sinv, gain)
    innov = meas - x[:n2]
    for i in range(n):
        for j in range(n2):
            x[i] += gain[i, j] * innov[j]
    kp = np.empty((n, n))
    _matmul_into(gain, p[:n2, :].copy(), kp)
    for i in range(n):
        for j in range(n):
            p[i, j] -= kp[i, j]
    for i in range(n):
        for j in range(i + 1, n):
            avg = 0.5 * (p[i, j] + p[j, i])
            p[i, j] = avg
            p[j, i] = avg


@njit(cache=True)
def tukey_weights_into(resid: np.ndarray, c: float, out: np.ndarray) -> None:
    """out <- Tukey biweights of resid scaled by its robust spread (1.4826 x the median absolute
    residual of every third pixel, plenty for a spread; + 1e-3 so a perfect fit is no 0/0)."""
    n = resid.shape[0]
    sample = np.empty((n + 2) // 3)
    for i in range(sample.shape[0]):
        sample[i] = abs(resid[3 * i])
    scale = c * (1.4826 * np.median(sample) + 1e-3)
    for i in range(n):
        z = resid[i] / scale
        out[i] = (1.0 - z * z) ** 2 if abs(z) < 1.0 else 0.0


@njit(cache=True, fastmath={"reassoc", "contract", "nsz"})  # sums vectorised
def weighted_normal_into(jac_t: np.ndarray, weights: np.ndarray, a: np.ndarray) -> None:
    """a (k, k) <- jac_t diag(weights) jac_t^T for jac_t (k, n): a weighted normal matrix, one
    vectorised column sum per entry."""
    k, n = jac_t.shape
    for m in range(k):
        for q in range(m + 1):
            acc = 0.0
            for i in range(n):
                acc += jac_t[m, i] * weights[i] * jac_t[q, i]
            a[m, q] = acc
            a[q, m] = acc


@njit(cache=True, fastmath={"reassoc", "contract", "nsz"})  # sums vectorised; NaN checks kept
def template_refine(gray: np.ndarray, col: float, row: float, half: int, jac_t: np.ndarray, jtj_inv: np.ndarray,
                    iterations: int, tol: float, reweight: int, c: float,
                    prior: np.ndarray) -> tuple[float, float, float, int]:
    """Gauss-Newton of patch = gain * template(x - d) + offset (+ the illumination's gradient times
    the template) from (col, row); jac_t (6, n): the template's regressors, rows gain, offset,
    -gx, -gy, x * t, y * t (x, y across the patch in -1..1), jtj_inv their normal matrix's inverse
    (fixed: unweighted iterations cost one pass over the patch). The patch is
    the frame's bilinear sample at the (col, row)-centred grid (edge pixels replicated, as
    cv2.getRectSubPix). reweight > 0: that many first iterations recompute Tukey weights (with
    constant c) from the residuals, and the last weights hold after. prior (n,): every pixel's
    weight before those (jtj_inv is the normal matrix weighted by it). Returns (col, row, gain,
    status): status 0 converged or out of iterations, 1 gain collapsed, 2 wandered over 2 px,
    3 weighted normal matrix singular."""
    h, w = gray.shape
    size = 2 * half + 1
    n = size * size
    patch = np.empty(n)
    resid = np.empty(n)
    weights = prior.copy()
    a = np.empty((6, 6))
    inv = jtj_inv.copy()
    b = np.empty(6)
    x = np.empty(6)
    c0, r0 = col, row
    gain = 1.0
    for it in range(iterations):
        left, top = c0 - half, r0 - half
        ic, ir = int(np.floor(left)), int(np.floor(top))
        fc, fr = left - ic, top - ir
        w00, w01, w10, w11 = (1 - fc) * (1 - fr), fc * (1 - fr), (1 - fc) * fr, fc * fr
        if ic >= 0 and ir >= 0 and ic + size < w and ir + size < h:  # inside: no clamping
            for i in range(size):
                top, bottom = gray[ir + i, ic:ic + size + 1], gray[ir + i + 1, ic:ic + size + 1]
                for j in range(size):
                    patch[i * size + j] = (w00 * top[j] + w01 * top[j + 1] + w10 * bottom[j] + w11 * bottom[j + 1])
        else:
            for i in range(size):
                ra = min(max(ir + i, 0), h - 1)
                rb = min(max(ir + i + 1, 0), h - 1)
                for j in range(size):
                    ca = min(max(ic + j, 0), w - 1)
                    cb = min(max(ic + j + 1, 0), w - 1)
                    patch[i * size + j] = (w00 * gray[ra, ca] + w01 * gray[ra, cb]
                                           + w10 * gray[rb, ca] + w11 * gray[rb, cb])
        for m in range(6):
            acc = 0.0
            for k in range(n):
                acc += jac_t[m, k] * weights[k] * patch[k]
            b[m] = acc
        for m in range(6):
            acc = 0.0
            for q in range(6):
                acc += inv[m, q] * b[q]
            x[m] = acc
        gain, u, v = x[0], x[2], x[3]
        if it < reweight:  # the weights of the next solve, from this one's residuals
            for k in range(n):
                acc = patch[k]
                for m in range(6):
                    acc -= jac_t[m, k] * x[m]
                resid[k] = acc
            tukey_weights_into(resid, c, weights)
            for k in range(n):
                weights[k] *= prior[k]
            weighted_normal_into(jac_t, weights, a)
            if not spd_inverse(a, inv):
                return c0, r0, gain, 3
        if not gain > 0.2:
            return c0, r0, gain, 1
        dc, dr = u / gain, v / gain
        c0, r0 = c0 + dc, r0 + dr
        if abs(c0 - col) > 2 or abs(r0 - row) > 2:
            return c0, r0, gain, 2
        if dc * dc + dr * dr < tol * tol:
            break
    return c0, r0, gain, 0


@njit(cache=True, fastmath={"reassoc", "contract", "nsz"})  # sums vectorised
def dense_align(img: np.ndarray, px: np.ndarray, tv: np.ndarray, jac_t: np.ndarray, kind: int,
                centre: np.ndarray, radius: float, warp: np.ndarray, photo: np.ndarray, iterations: int,
                tol: float, robust: int, c: float, min_spread: float, hess: np.ndarray, out: np.ndarray) -> int:
    """Inverse-compositional Gauss-Newton of frame(warp x) = gain * key(x) + offset over the key's
    pixels px (n, 2) with values tv and Jacobian jac_t (g + 2, n): g warp rows, then key, 1.

    The increment's warp has `kind`'s freedom (0 translation, 1 euclidean, 2 similarity, 3 affine)
    about `centre`, its linear parameters in px at `radius`, so a unit step of any parameter moves
    the pixels by about a pixel; warp (2, 3, key -> frame) is composed with the increment's
    inverse, photo (gain, offset) updated in place. Weights: robust 0 none, 1 Huber, 2 Tukey, with
    constant c in robust spreads (1.4826 x the median absolute residual, at least min_spread: on
    a frame mostly clipped to black the median residual is 0) of this iteration's residuals. The frame is sampled bilinearly with exact float weights; pixels mapped outside it
    get weight 0. hess <- the last weighted normal matrix; out <- (spread, weight sum, inlier
    fraction (weight > 0.5), fraction of pixels inside the frame, iterations, the last step's
    largest displacement in px). Returns 0 converged (or out of iterations), 1 normal matrix
    singular, 2 fewer than 3 * (g + 2) pixels inside the frame."""
    h, w = img.shape
    k, n = jac_t.shape
    g = k - 2
    resid = np.empty(n)
    wts = np.empty(n)
    wr = np.empty(n)
    absr = np.empty(n)
    a = np.empty((k, k))
    inv = np.empty((k, k))
    rhs = np.empty(k)
    step = np.empty(k)
    cx, cy = centre[0], centre[1]
    for it in range(iterations):
        gain, offset = photo[0], photo[1]
        m = 0
        for i in range(n):
            x = warp[0, 0] * px[i, 0] + warp[0, 1] * px[i, 1] + warp[0, 2]
            y = warp[1, 0] * px[i, 0] + warp[1, 1] * px[i, 1] + warp[1, 2]
            if not (x >= 0.0 and y >= 0.0 and x < w - 1 and y < h - 1):
                wts[i] = 0.0
                resid[i] = 0.0
                continue
            ix, iy = int(x), int(y)
            fx, fy = x - ix, y - iy
            v = ((1 - fx) * (1 - fy) * img[iy, ix] + fx * (1 - fy) * img[iy, ix + 1]
                 + (1 - fx) * fy * img[iy + 1, ix] + fx * fy * img[iy + 1, ix + 1])
            r = v - (gain * tv[i] + offset)
            resid[i] = r
            wts[i] = 1.0
            absr[m] = abs(r)
            m += 1
        out[3] = m / n
        if m < 3 * k:
            return 2
        spread = max(1.4826 * np.median(absr[:m:2]), min_spread, 1e-3)  # (every other pixel: plenty for a spread)
        out[0] = spread
        limit = c * spread
        wsum = 0.0
        good = 0
        si = st = sii = stt = 0.0
        for i in range(n):
            r = resid[i]
            if robust == 2:
                z = r / limit
                wt = (1.0 - z * z) ** 2 if abs(z) < 1.0 else 0.0
            elif robust == 1:
                wt = 1.0 if abs(r) <= limit else limit / abs(r)
            else:
                wt = 1.0
            wt *= wts[i]
            wts[i] = wt
            wr[i] = wt * r
            wsum += wt
            v = r + gain * tv[i] + offset
            si += wt * v
            st += wt * tv[i]
            sii += wt * v * v
            stt += wt * tv[i] * tv[i]
            good += wt > 0.5
        for p in range(k):
            acc = 0.0
            for i in range(n):
                acc += jac_t[p, i] * wr[i]
            rhs[p] = acc
        weighted_normal_into(jac_t, wts, a)
        for p in range(k):
            for q in range(k):
                hess[p, q] = a[p, q]
        out[1] = wsum
        out[2] = good / m
        if not spd_inverse(a, inv):
            return 1
        for p in range(k):
            acc = 0.0
            for q in range(k):
                acc += inv[p, q] * rhs[q]
            step[p] = acc
        # gain and offset by matching the weighted means and spreads of frame and key: a least-
        # squares gain regresses the frame on a noisy key and shrinks towards 0 where the key's
        # noise is a large part of its variance (a sparse or dim scene); the spreads carry the same
        # noise in both frames of one camera
        var_t = stt / wsum - (st / wsum) ** 2
        var_i = sii / wsum - (si / wsum) ** 2
        if var_t > 0.0 and var_i > 0.0:
            photo[0] = np.sqrt(var_i / var_t)
            photo[1] = si / wsum - photo[0] * st / wsum
        else:
            photo[0] = gain + step[g]
            photo[1] = offset + step[g + 1]
        # the increment D: x -> centre + lin (x - centre) + t, from the geometric step / gain
        tx, ty = step[0] / gain, step[1] / gain
        l00, l01, l10, l11 = 1.0, 0.0, 0.0, 1.0
        if kind == 1:
            ang = step[2] / gain / radius
            l00, l01, l10, l11 = np.cos(ang), -np.sin(ang), np.sin(ang), np.cos(ang)
        elif kind == 2:
            s, t = step[2] / gain / radius, step[3] / gain / radius
            l00, l01, l10, l11 = 1.0 + s, -t, t, 1.0 + s
        elif kind == 3:
            l00, l01 = 1.0 + step[2] / gain / radius, step[3] / gain / radius
            l10, l11 = step[4] / gain / radius, 1.0 + step[5] / gain / radius
        det = l00 * l11 - l01 * l10
        if not abs(det) > 1e-9:
            return 1
        # D^-1: y -> centre + lin^-1 (y - centre - t); then warp <- warp o D^-1
        i00, i01, i10, i11 = l11 / det, -l01 / det, -l10 / det, l00 / det
        e0 = cx - (i00 * (cx + tx) + i01 * (cy + ty))
        e1 = cy - (i10 * (cx + tx) + i11 * (cy + ty))
        w00, w01, w02 = warp[0, 0], warp[0, 1], warp[0, 2]
        w10, w11, w12 = warp[1, 0], warp[1, 1], warp[1, 2]
        warp[0, 0] = w00 * i00 + w01 * i10
        warp[0, 1] = w00 * i01 + w01 * i11
        warp[0, 2] = w00 * e0 + w01 * e1 + w02
        warp[1, 0] = w10 * i00 + w11 * i10
        warp[1, 1] = w10 * i01 + w11 * i11
        warp[1, 2] = w10 * e0 + w11 * e1 + w12
        moved = abs(tx) + abs(ty) + radius * (abs(l00 - 1.0) + abs(l01) + abs(l10) + abs(l11 - 1.0))
        out[4] = it + 1
        out[5] = moved
        if moved < tol:
            break
    return 0

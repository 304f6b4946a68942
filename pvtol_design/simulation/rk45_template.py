"""The numba-compiled RK45 integrators, as text appended to each generated loop module.

This file is not imported as it stands: `pvtol_design.simulation.compile_cache` appends it to
a loop module that defines, before it, ``rhs_into(t, y, ext, p, out)`` (njit), ``check(y)``
(njit, 0 to go on, else a status code), ``CACHE`` (whether numba caches on disk) and imports
``numba``, ``numpy as np`` and the tableau and constants of `pvtol_design.simulation.integrate`.
Being module-level code of a real file, every function here can be cached by numba
(closures and exec'd code cannot). It is scipy's RK45 step control, as `integrate.rk45_batch`.

dense(y0, t_eval, ext, p, rtol, atol, bound, max_step) -> (ys, n_out, t_end, status):
    one trajectory with its states at the times t_eval (ys[:n_out] were reached).
batch(y0s, t_final, exts, ps, rtol, atol, bound, max_step) -> (y_end, t_end, status):
    trajectories in rows, run in parallel.
"""



@numba.njit(cache=CACHE)
def codes_of(y, bound):
    for i in range(y.shape[0]):
        if not (abs(y[i]) <= bound):
            return DIVERGED
    return check(y)

@numba.njit(cache=CACHE)
def rms(v):
    acc = 0.0
    for i in range(v.shape[0]):
        acc += v[i] * v[i]
    return np.sqrt(acc / v.shape[0])

@numba.njit(cache=CACHE)
def initial_step(t0, y0, f0, t_bound, ext, p, rtol, atol, work):
    interval = t_bound - t0
    if interval == 0.0:  # as scipy: no step on an empty interval (and no 0 / 0 below)
        return 0.0
    scale = atol + np.abs(y0) * rtol
    d0 = rms(y0 / scale)
    d1 = rms(f0 / scale)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    h0 = min(h0, interval)
    rhs_into(t0 + h0, y0 + h0 * f0, ext, p, work)
    d2 = rms((work - f0) / scale) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1 / 5)
    return min(100 * h0, h1, interval)

@numba.njit(cache=CACHE)
def step(t, y, f, h_abs, t_final, ext, p, rtol, atol, max_step, k, ytmp):
    """One accepted step (retrying rejected ones): returns t_new, y_new, h_abs, ok."""
    n = y.shape[0]
    min_step = 10 * abs(np.nextafter(t, np.inf) - t)
    if h_abs > max_step:
        h_abs = max_step
    elif h_abs < min_step:
        h_abs = min_step
    rejected = False
    while True:
        if h_abs < min_step:
            return t, y, h_abs, False
        t_new = t + h_abs
        if t_new > t_final:
            t_new = t_final
        h = t_new - t
        h_abs = abs(h)
        k[0, :] = f
        for s in range(1, 6):
            for i in range(n):
                acc = 0.0
                for j in range(s):
                    acc += A[s, j] * k[j, i]
                ytmp[i] = y[i] + acc * h
            rhs_into(t + C[s] * h, ytmp, ext, p, k[s])
        y_new = np.empty(n)
        for i in range(n):
            acc = 0.0
            for j in range(6):
                acc += B[j] * k[j, i]
            y_new[i] = y[i] + h * acc
        rhs_into(t_new, y_new, ext, p, k[6])
        err2 = 0.0
        for i in range(n):
            acc = 0.0
            for j in range(7):
                acc += E[j] * k[j, i]
            sc = atol + max(abs(y[i]), abs(y_new[i])) * rtol
            v = acc * h / sc
            err2 += v * v
        err = np.sqrt(err2 / n)
        if err < 1:
            if err == 0:
                factor = MAX_FACTOR
            else:
                factor = min(MAX_FACTOR, SAFETY * err**ERROR_EXPONENT)
            if rejected:
                factor = min(1.0, factor)
            return t_new, y_new, h_abs * factor, True
        if np.isfinite(err):
            h_abs *= max(MIN_FACTOR, SAFETY * err**ERROR_EXPONENT)
        else:
            h_abs *= MIN_FACTOR
        rejected = True

@numba.njit(cache=CACHE)
def dense(y0, t_eval, ext, p, rtol, atol, bound, max_step=np.inf):
    n = y0.shape[0]
    n_eval = t_eval.shape[0]
    t_final = t_eval[n_eval - 1]
    ys = np.full((n_eval, n), np.nan)
    k = np.empty((7, n))
    ytmp = np.empty(n)
    y = y0.copy()
    t = t_eval[0]
    ys[0, :] = y
    n_out = 1
    status = codes_of(y, bound)
    if status != 0:
        return ys, n_out, t, status
    f = np.empty(n)
    rhs_into(t, y, ext, p, f)
    h_abs = min(initial_step(t, y, f, t_final, ext, p, rtol, atol, ytmp), max_step)
    q = np.empty((n, 4))
    while t < t_final:
        t_new, y_new, h_abs, ok = step(t, y, f, h_abs, t_final, ext, p, rtol, atol, max_step, k, ytmp)
        if not ok:
            return ys, n_out, t, FAILED
        h = t_new - t
        # dense output on (t, t_new]: y(t + x h) = y + h Q [x, x^2, x^3, x^4]
        for i in range(n):
            for c in range(4):
                acc = 0.0
                for j in range(7):
                    acc += k[j, i] * P[j, c]
                q[i, c] = acc
        while n_out < n_eval and t_eval[n_out] <= t_new:
            x = (t_eval[n_out] - t) / h
            for i in range(n):
                ys[n_out, i] = y[i] + h * (
                    q[i, 0] * x + q[i, 1] * x**2 + q[i, 2] * x**3 + q[i, 3] * x**4
                )
            n_out += 1
        t = t_new
        y = y_new
        f[:] = k[6]
        status = codes_of(y, bound)
        if status != 0:
            return ys, n_out, t, status
    return ys, n_out, t, OK

@numba.njit(cache=CACHE, parallel=True)
def batch(y0s, t_final, exts, ps, rtol, atol, bound, max_step=np.inf):
    n_traj = y0s.shape[0]
    n = y0s.shape[1]
    y_end = np.empty((n_traj, n))
    t_end = np.empty(n_traj)
    status = np.empty(n_traj, dtype=np.int64)
    for r in numba.prange(n_traj):
        ext = exts[r]
        p = ps[r]
        k = np.empty((7, n))
        ytmp = np.empty(n)
        y = y0s[r].copy()
        t = 0.0
        code = codes_of(y, bound)
        if code == 0:
            f = np.empty(n)
            rhs_into(t, y, ext, p, f)
            h_abs = min(initial_step(t, y, f, t_final, ext, p, rtol, atol, ytmp), max_step)
            while t < t_final:
                t, y, h_abs, ok = step(t, y, f, h_abs, t_final, ext, p, rtol, atol, max_step, k, ytmp)
                if not ok:
                    code = FAILED
                    break
                f[:] = k[6]
                code = codes_of(y, bound)
                if code != 0:
                    break
        y_end[r] = y
        t_end[r] = t
        status[r] = code
    return y_end, t_end, status



# ---------------------------------------------------------------------------------------
# Sampled-data runs (a loop fused with a held block: `fast.fuse(system, hold=NAME)`). The
# module then also defines ``command_into(t, y, ext, p, out)`` (the held block's outputs now)
# and its ``rhs_into`` reads the held values from ``ext[n_ext:]``.


@numba.njit(cache=CACHE)
def interpolate_into(ys, n_out, t_eval, t, t_new, y, k):
    """Write scipy's RK45 interpolant of the step (t, t_new] at the t_eval it covers."""
    n = y.shape[0]
    h = t_new - t
    while n_out < t_eval.shape[0] and t_eval[n_out] <= t_new:
        x = (t_eval[n_out] - t) / h
        for i in range(n):
            acc = 0.0
            for c in range(4):
                q = 0.0
                for j in range(7):
                    q += k[j, i] * P[j, c]
                acc += q * x ** (c + 1)
            ys[n_out, i] = y[i] + h * acc
        n_out += 1
    return n_out


@numba.njit(cache=CACHE)
def sampled(y0, t_eval, ext, p, rtol, atol, bound, max_step, ts, delay, n_held):
    """One sampled-data run: the held block samples every ts, its output applies after delay.

    Sample k at t_k = t0 + k ts computes u_k from the state x(t_k); u_k drives the loop from
    t_k + delay until the next command applies. Before the first one, the held value is u_0
    (as if the controller had run just before the start). Returns
    (ys, us, n_out, t_end, status, y_end): states and held values at t_eval.
    """
    n = y0.shape[0]
    n_ext = ext.shape[0]
    n_eval = t_eval.shape[0]
    t0 = t_eval[0]
    t_final = t_eval[n_eval - 1]
    e = np.empty(n_ext + n_held)
    e[:n_ext] = ext
    e[n_ext:] = 0.0
    cmd = np.empty(n_held)
    command_into(t0, y0, e, p, cmd)
    e[n_ext:] = cmd
    depth = int(delay / ts) + 2  # commands in flight at most
    queue_t = np.empty(depth)
    queue_u = np.empty((depth, n_held))
    head = 0
    count = 0
    if delay > 0.0:  # u_0 applies at delay too (no change), keep the queue consistent
        queue_t[0] = t0 + delay
        queue_u[0] = cmd
        count = 1
    ys = np.full((n_eval, n), np.nan)
    us = np.full((n_eval, n_held), np.nan)
    y = y0.copy()
    ys[0, :] = y
    us[0, :] = e[n_ext:]
    n_out = 1
    status = codes_of(y, bound)
    if status != 0:
        return ys, us, n_out, t0, status, y
    k = np.empty((7, n))
    ytmp = np.empty(n)
    f = np.empty(n)
    rhs_into(t0, y, e, p, f)
    h_abs = min(initial_step(t0, y, f, t_final, e, p, rtol, atol, ytmp), max_step)
    t = t0
    sample = 1
    while t < t_final:
        next_sample = t0 + sample * ts
        seg_end = min(next_sample, t_final)
        if count > 0 and queue_t[head] < seg_end:
            seg_end = queue_t[head]
        while t < seg_end:
            t_new, y_new, h_abs, ok = step(t, y, f, h_abs, seg_end, e, p, rtol, atol, max_step, k, ytmp)
            if not ok:
                return ys, us, n_out, t, FAILED, y
            start = n_out
            n_out = interpolate_into(ys, n_out, t_eval, t, t_new, y, k)
            for r in range(start, n_out):
                us[r, :] = e[n_ext:]
            t = t_new
            y = y_new
            f[:] = k[6]
            status = codes_of(y, bound)
            if status != 0:
                return ys, us, n_out, t, status, y
        if t >= t_final:
            break
        if count > 0 and queue_t[head] == t:  # an older command arrives first
            e[n_ext:] = queue_u[head]
            head = (head + 1) % depth
            count -= 1
        if t == next_sample:
            command_into(t, y, e, p, cmd)
            sample += 1
            if delay == 0.0:
                e[n_ext:] = cmd
            else:
                slot = (head + count) % depth
                arrive = t + delay
                grid = t0 + np.round((arrive - t0) / ts) * ts
                if abs(arrive - grid) <= 1e-9 * ts:  # on a sample instant: no sliver of a segment
                    arrive = grid
                queue_t[slot] = arrive
                queue_u[slot] = cmd
                count += 1
        rhs_into(t, y, e, p, f)  # the held input changed: the derivative jumps
    return ys, us, n_out, t, OK, y


@numba.njit(cache=CACHE, parallel=True)
def batch_sampled(y0s, t_final, exts, ps, rtol, atol, bound, max_step, ts, delay, n_held):
    """`sampled` for trajectories in rows, in parallel: (y_end, t_end, status)."""
    n_traj = y0s.shape[0]
    n = y0s.shape[1]
    y_end = np.empty((n_traj, n))
    t_end = np.empty(n_traj)
    status = np.empty(n_traj, dtype=np.int64)
    t_eval = np.array([0.0, t_final])
    for r in numba.prange(n_traj):
        _, _, _, te, code, ye = sampled(y0s[r], t_eval, exts[r], ps[r], rtol, atol, bound, max_step, ts, delay, n_held)
        y_end[r] = ye
        t_end[r] = te
        status[r] = code
    return y_end, t_end, status

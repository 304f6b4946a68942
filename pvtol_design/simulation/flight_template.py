"""The numba-compiled flight loop, as text appended to each generated flight module.

This file is not imported as it stands: `pvtol_design.simulation.flight_kernel` appends it to
a module that defines, before it, ``law_into(t, xc, xh, y_d, p, out)`` (the controller's f,
tau), ``law_update_into(t, xc, xh, y_d, p, out)`` (its state derivatives; ``HAS_UPDATE``),
``plant_into(x, u0, u1, d0, d1, d2, p, out)`` (the generated open-air right-hand side),
``jacobian_into(x, u0, u1, p, out)`` (its generated Jacobian, d = 0), ``CACHE`` and imports
``numba`` and ``numpy as np``. Module-level code of a real file, so numba caches it on disk.

It is `pvtol_design.simulation.open_air.fly`'s loop, run by run (in parallel over runs):
sense, correct (none, KF, EKF as `pvtol_design.controllers.estimators` computes them: the
Taylor `expm` with scaling and squaring, Van Loan, the Joseph form), command (forward Euler
for the controller's states), record, stop tests, predict, RK4 plant steps with the command
held, the wind at stage times and the gust held over each step. The draws come in as arrays.

flight(runs, k_begin, k_last, resume, stop_own, reals, ints, env, filt, carry, rec):
    runs[j] flies samples k_begin[j] .. k_last (after one step from k_begin[j] - 1 when
    `resume`), stopping at its own stop when `stop_own`; `carry` (x, xc, mean, cov, u) holds
    each run's state between calls and `rec` the recorded samples (in place).
flight_serial(...): the same in the calling thread (for one run).
"""



@numba.njit(cache=CACHE, error_model="numpy")
def matmul_into(a, b, out):
    for i in range(a.shape[0]):
        for j in range(b.shape[1]):
            acc = 0.0
            for m in range(a.shape[1]):
                acc += a[i, m] * b[m, j]
            out[i, j] = acc


@numba.njit(cache=CACHE, error_model="numpy")
def mm6(a, b, out):
    """out = a @ b for 6 x 6 matrices (fixed bounds: the compiler unrolls them)."""
    for i in range(6):
        for j in range(6):
            acc = 0.0
            for m in range(6):
                acc += a[i, m] * b[m, j]
            out[i, j] = acc


@numba.njit(cache=CACHE, error_model="numpy")
def mm6_nt(a, b, out):
    """out = a @ b.T for 6 x 6 matrices."""
    for i in range(6):
        for j in range(6):
            acc = 0.0
            for m in range(6):
                acc += a[i, m] * b[j, m]
            out[i, j] = acc


@numba.njit(cache=CACHE, error_model="numpy")
def symmetrize(a):
    for i in range(a.shape[0]):
        for j in range(i + 1, a.shape[0]):
            mean = (a[i, j] + a[j, i]) / 2
            a[i, j] = mean
            a[j, i] = mean


@numba.njit(cache=CACHE, error_model="numpy")
def rk4_into(x, u0, u1, ds, dm, de, h, p, work):
    """One classical RK4 step of the open-air plant in place (as `open_air._rk4`)."""
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    plant_into(x, u0, u1, ds[0], ds[1], ds[2], p, k1)
    for i in range(6):
        tmp[i] = x[i] + h / 2 * k1[i]
    plant_into(tmp, u0, u1, dm[0], dm[1], dm[2], p, k2)
    for i in range(6):
        tmp[i] = x[i] + h / 2 * k2[i]
    plant_into(tmp, u0, u1, dm[0], dm[1], dm[2], p, k3)
    for i in range(6):
        tmp[i] = x[i] + h * k3[i]
    plant_into(tmp, u0, u1, de[0], de[1], de[2], p, k4)
    for i in range(6):
        x[i] = x[i] + h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i])


@numba.njit(cache=CACHE, error_model="numpy")
def van_loan_into(a, qc, ts, degree, phi, qd, w, o):
    """`estimators.van_loan` of one 6x6 `a` (work arrays w[o:o + 8]): exp([[-A, Qc], [0, A^T]] ts) by `estimators.expm`
    (its 1-norm scaling, Taylor `degree` by Horner, squarings) on the blocks of the upper
    block-triangular matrix; the (1, 1) block only when it is squared."""
    x11, x12, x22, o11, o12, o22, t1, t2 = w[o], w[o + 1], w[o + 2], w[o + 3], w[o + 4], w[o + 5], w[o + 6], w[o + 7]
    norm = 0.0
    for j in range(6):
        c1 = 0.0
        c2 = 0.0
        for i in range(6):
            c1 += abs(-a[i, j] * ts)
            c2 += abs(qc[i, j] * ts) + abs(a[j, i] * ts)
        norm = max(norm, c1, c2)
    squarings = 0
    if norm > 1 and np.isfinite(norm):
        squarings = max(0, int(np.ceil(np.log2(norm))))
    scale = 2.0**squarings
    for i in range(6):
        for j in range(6):
            x11[i, j] = (-a[i, j] * ts) / scale
            x12[i, j] = (qc[i, j] * ts) / scale
            x22[i, j] = (a[j, i] * ts) / scale
            eye = 1.0 if i == j else 0.0
            o11[i, j] = eye
            o12[i, j] = 0.0
            o22[i, j] = eye
    for k in range(degree, 0, -1):
        mm6(x11, o12, t1)
        mm6(x12, o22, t2)
        for i in range(6):
            for j in range(6):
                o12[i, j] = (t1[i, j] + t2[i, j]) / k
        mm6(x22, o22, t1)
        for i in range(6):
            for j in range(6):
                o22[i, j] = (1.0 if i == j else 0.0) + t1[i, j] / k
        if squarings:
            mm6(x11, o11, t1)
            for i in range(6):
                for j in range(6):
                    o11[i, j] = (1.0 if i == j else 0.0) + t1[i, j] / k
    for _ in range(squarings):
        mm6(o11, o12, t1)
        mm6(o12, o22, t2)
        for i in range(6):
            for j in range(6):
                o12[i, j] = t1[i, j] + t2[i, j]
        mm6(o11, o11, t1)
        o11[:, :] = t1
        mm6(o22, o22, t1)
        o22[:, :] = t1
    for i in range(6):
        for j in range(6):
            phi[i, j] = o22[j, i]
    mm6(phi, o12, qd)
    symmetrize(qd)


@numba.njit(cache=CACHE, error_model="numpy")
def solve_into(lu, rhs):
    """rhs <- lu^-1 rhs in place (lu destroyed): Gaussian elimination with partial pivoting,
    the LU of LAPACK's gesv that numpy.linalg.solve calls; k x k."""
    n = lu.shape[0]
    for c in range(n):
        pivot = c
        for i in range(c + 1, n):
            if abs(lu[i, c]) > abs(lu[pivot, c]):
                pivot = i
        if pivot != c:
            for j in range(n):
                lu[c, j], lu[pivot, j] = lu[pivot, j], lu[c, j]
            for j in range(rhs.shape[1]):
                rhs[c, j], rhs[pivot, j] = rhs[pivot, j], rhs[c, j]
        for i in range(c + 1, n):
            factor = lu[i, c] / lu[c, c]
            for j in range(c + 1, n):
                lu[i, j] -= factor * lu[c, j]
            for j in range(rhs.shape[1]):
                rhs[i, j] -= factor * rhs[c, j]
    for c in range(n - 1, -1, -1):
        for j in range(rhs.shape[1]):
            acc = rhs[c, j]
            for i in range(c + 1, n):
                acc -= lu[c, i] * rhs[i, j]
            rhs[c, j] = acc / lu[c, c]


@numba.njit(cache=CACHE, error_model="numpy")
def correct_into(kind, z, mean, cov, c_mat, gain_kf, r_mat, w):
    """The filtered estimate in `mean` (KF: fixed gain; EKF: gain from `cov`, Joseph form)."""
    nz = z.shape[0]
    gain = gain_kf
    if kind == 2:
        pct, s, xt, gain, factor, t1, t2, rk = w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7]
        for i in range(6):
            for j in range(nz):
                acc = 0.0
                for m in range(6):
                    acc += cov[i, m] * c_mat[j, m]
                pct[i, j] = acc
        matmul_into(c_mat, pct, s)
        for i in range(nz):
            for j in range(nz):
                s[i, j] += r_mat[i, j]
            for j in range(6):
                xt[i, j] = pct[j, i]
        solve_into(s, xt)
        for i in range(6):
            for j in range(nz):
                gain[i, j] = xt[j, i]
    innovation = w[21][0]
    for i in range(nz):
        acc = 0.0
        for j in range(6):
            acc += c_mat[i, j] * mean[j]
        innovation[i] = z[i] - acc
    for i in range(6):
        acc = 0.0
        for j in range(nz):
            acc += gain[i, j] * innovation[j]
        mean[i] = mean[i] + acc
    if kind == 2:
        matmul_into(gain, c_mat, factor)
        for i in range(6):
            for j in range(6):
                factor[i, j] = (1.0 if i == j else 0.0) - factor[i, j]
        mm6(factor, cov, t1)
        mm6_nt(t1, factor, t2)
        matmul_into(gain, r_mat, rk)
        for i in range(6):
            for j in range(6):
                acc = 0.0
                for m in range(nz):
                    acc += rk[i, m] * gain[j, m]
                t1[i, j] = acc
        for i in range(6):
            for j in range(6):
                cov[i, j] = t2[i, j] + t1[i, j]
        symmetrize(cov)


@numba.njit(cache=CACHE, error_model="numpy")
def predict_into(kind, u, mean, cov, filt, ts, model_substeps, degree, w, rk4_work):
    """The prior at the next sample: KF exp(A Ts) and ZOH; EKF Van Loan on the Jacobian at the
    filtered estimate, then the mean by RK4 (d = 0), as `estimators`."""
    _, ad, bd, u_hover, p_model, qc, _ = filt
    if kind == 1:
        new = w[21][1]
        for i in range(6):
            acc = 0.0
            for j in range(6):
                acc += ad[i, j] * mean[j]
            acc2 = bd[i, 0] * (u[0] - u_hover[0]) + bd[i, 1] * (u[1] - u_hover[1])
            new[i] = acc + acc2
        mean[:] = new
        return
    jac, phi, qd, t1, t2 = w[8], w[9], w[10], w[11], w[12]
    jacobian_into(mean, u[0], u[1], p_model, jac)
    van_loan_into(jac, qc, ts, degree, phi, qd, w, 13)
    mm6(phi, cov, t1)
    mm6_nt(t1, phi, t2)
    for i in range(6):
        for j in range(6):
            cov[i, j] = t2[i, j] + qd[i, j]
    symmetrize(cov)
    zero = w[21][2, :3]
    h = ts / model_substeps
    for _ in range(model_substeps):
        rk4_into(mean, u[0], u[1], zero, zero, zero, h, p_model, rk4_work)


@numba.njit(cache=CACHE, error_model="numpy")
def stop_code(x, xhat, reals, check_singular):
    """0 go on, 1 diverged (bound, tumble, non-finite), 2 singular (|theta_hat| at the pole)."""
    state_bound, theta_bound, singular_limit = reals[3], reals[4], reals[5]
    for i in range(6):
        if not np.isfinite(x[i]) or abs(x[i]) > state_bound:
            return 1
    if abs(x[4]) > theta_bound:
        return 1
    if check_singular and abs(xhat[4]) >= singular_limit:
        return 2
    return 0


@numba.njit(cache=CACHE, error_model="numpy")
def sense_into(r, k, x, env, has_noise, z):
    """z = C x + S n_k (the measurements), or the exact state."""
    noise, c_mat, root = env[1], env[4], env[5]
    if not has_noise:
        z[:] = x
        return
    for i in range(z.shape[0]):
        acc = 0.0
        for j in range(6):
            acc += c_mat[i, j] * x[j]
        acc2 = 0.0
        for j in range(z.shape[0]):
            acc2 += root[i, j] * noise[k, j, r]
        z[i] = acc + acc2


@numba.njit(cache=CACHE, error_model="numpy")
def advance(r, k, alive, x, u, mean, cov, reals, ints, env, filt, w, rk4_work):
    """From sample k to k + 1: the estimator's prediction, the plant's RK4 steps (alive runs)."""
    ts, h = reals[0], reals[1]
    substeps, kind, has_gust = ints[0], ints[1], ints[3]
    if kind:
        predict_into(kind, u, mean, cov, filt, ts, ints[4], ints[5], w, rk4_work)
    if not alive:
        return
    gust, winds, ends, p_plant = env[0], env[2], env[3], env[6]
    ds, dm, de = w[21][3, :3], w[21][4, :3], w[21][5, :3]
    for j in range(substeps):
        i = k * substeps + j
        for c in range(3):
            held = gust[i, c, r] if has_gust else 0.0
            ds[c] = winds[c, 2 * i] + held
            dm[c] = winds[c, 2 * i + 1] + held
            de[c] = ends[c, i] + held
        rk4_into(x, u[0], u[1], ds, dm, de, h, p_plant, rk4_work)


@numba.njit(cache=CACHE, error_model="numpy")
def fly_run(r, k0, k_last, resume, stop_own, reals, ints, env, filt, carry, rec):
    """One run's samples k0 .. k_last (`flight`)."""
    ts, y_d = reals[0], reals[2]
    substeps, kind, has_noise, has_gust, check_singular = ints[0], ints[1], ints[2], ints[3], ints[6]
    gust, winds, p_ctrl, c_mat, r_mat = env[0], env[2], env[7], env[4], filt[6]
    x, xc, mean, cov, u = carry[0][r], carry[1][r], carry[2][r], carry[3][r], carry[4][r]
    states, estimates, commands, dist, outcome, t_end, stop_k = rec
    nz = c_mat.shape[0] if has_noise else 6
    z, dxc = np.empty(nz), np.empty(xc.shape[0])
    w = [np.empty((6, nz)), np.empty((nz, nz)), np.empty((nz, 6)), np.empty((6, nz)), np.empty((6, 6)),
         np.empty((6, 6)), np.empty((6, 6)), np.empty((6, nz))]
    w += [np.empty((6, 6)) for _ in range(13)]
    w.append(np.zeros((6, 6)))  # vectors: innovation, KF mean, zero d, stage winds
    rk4_work = np.empty((5, 6))
    gain_kf = filt[0]
    for k in range(k0, k_last + 1):
        if k > k0 or resume:
            advance(r, k - 1, outcome[r] == 0, x, u, mean, cov, reals, ints, env, filt, w, rk4_work)
        t = k * ts
        alive = outcome[r] == 0
        states[r, :, k] = x
        sense_into(r, k, x, env, has_noise, z)
        if kind:
            correct_into(kind, z, mean, cov, c_mat, gain_kf, r_mat, w)
            xhat = mean
        else:
            xhat = z
        law_into(t, xc, xhat, y_d, p_ctrl, u)
        if HAS_UPDATE:
            law_update_into(t, xc, xhat, y_d, p_ctrl, dxc)
            for i in range(xc.shape[0]):
                xc[i] = xc[i] + ts * dxc[i]
        estimates[r, :, k] = xhat
        commands[r, :, k] = u
        for c in range(3):
            dist[r, c, k] = winds[c, 2 * k * substeps] + (gust[k * substeps, c, r] if has_gust else 0.0)
        code = stop_code(x, xhat, reals, check_singular) if alive else 0
        if code:
            outcome[r] = code
            t_end[r] = t
            stop_k[r] = k
            if stop_own:
                return


@numba.njit(cache=CACHE, parallel=True, error_model="numpy")
def flight(runs, k_begin, k_last, resume, stop_own, reals, ints, env, filt, carry, rec):
    for j in numba.prange(runs.shape[0]):
        fly_run(runs[j], k_begin[j], k_last, resume, stop_own, reals, ints, env, filt, carry, rec)


@numba.njit(cache=CACHE, error_model="numpy")
def flight_serial(runs, k_begin, k_last, resume, stop_own, reals, ints, env, filt, carry, rec):
    """`flight` in this thread: one run needs no parallel region (whose threads a loaded
    machine schedules late: ~40 ms a call measured under a load of 7 on 2 cores)."""
    for j in range(runs.shape[0]):
        fly_run(runs[j], k_begin[j], k_last, resume, stop_own, reals, ints, env, filt, carry, rec)

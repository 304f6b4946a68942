"""Lyapunov certificates of the region of attraction, proved by sums of squares (issue 19).

For a closed loop (a controller of `pvtol_design.controllers` on the nonlinear plant of
`pvtol_design.model.symbolic`), `certify` returns a Lyapunov function V of the state error
e = (x, xdot, y - y_d, ydot, theta, thetadot) and the largest level rho (bisection) for
which an S-procedure SOS program proves

    V(e) > 0 and dV/dt(e) <= -eps |e|^2 < 0 on {V <= rho} minus hover,

so {V <= rho} is invariant and every state in it is brought to hover.

The polynomial closed loop
--------------------------
The vector field is derived with sympy from the plant (`symbolic.derive_model`) and the
controller's own law function (the very numpy function the simulations run, evaluated on
sympy symbols: one source of truth), in the variables z = (e, s, q) with s = sin theta and
q = cos theta - 1 (so hover is z = 0). A law with a branch (a saturation, `_safe_cos`) cannot
be evaluated on symbols: it has no polynomial form and is refused with a `ValueError`.

theta itself appears beside sin and cos: in Algorithm 1's u1 = k1 theta + ... (eq 23) and in
the LQR's K e. It is kept as a variable, and (theta, s, q) are tied by constraints that the
true (theta, sin theta, cos theta - 1) satisfies for *every* real theta, so any proof over
the relaxed set holds on the true one (sound) and no bound on theta is needed:

- h  = s^2 + q^2 + 2 q = 0                     (sin^2 + cos^2 = 1);
- g0 = theta^2 - s^2 >= 0                      (|sin theta| <= |theta|);
- g1 = theta (theta - s) >= 0                  (theta - sin theta has the sign of theta);
- g2 = theta s - theta^2 + theta^4 / 6 >= 0    (theta (sin theta - theta + theta^3 / 6) >= 0);
- g3 = q + theta^2 / 2 >= 0                    (cos theta >= 1 - theta^2 / 2);

and one that holds on a stated bound |theta| <= theta_bar only, which ties s to theta at
second order (without it the degree-2 part of the program sees s - theta as free):

- g4 = (theta_bar^2 / 36) theta^4 - (theta - s)^2 >= 0   (|theta - sin theta| <= |theta|^3 / 6).

theta_bar is the theta half-width of {V <= rho_hi}, rho_hi the bisection's upper end, so the
certified set {V <= rho}, rho <= rho_hi, stays inside |theta| <= theta_bar (`certify` checks
it: ``theta_max <= theta_bar``).

The SOS program (fixed V and rho; bisection on rho):

    -dV/dt - eps |e|^2 = sigma_main + lambda (rho - V) + sum_i sigma_i g_i + p h,

sigma_main, lambda, sigma_i SOS (Gram matrices), p a free polynomial. dV/dt is the gradient
of V times the polynomial field. V is quadratic, V = e' P e with A' P + P A = -I for the
hover linearization A (continuous Lyapunov equation). The polynomial field carries the
design's numbers in float64 (sympy Floats of 53 bits): its error, ~1e-15 of the linear
terms, is far inside the margin eps |e|^2. Degree 4 (alternating a V-step and a multiplier
step) is not implemented yet: `DEGREES` offers 2 only.

Measured (CLARABEL, 2 shared cores, 10^6 samples and 1000 flights each): on the paper's
vehicle, Algorithm 1 with poles -1, -1, -1, -1 level 0.01103 (|theta| <= 0.105 rad in the
set), the LQR (Q = I, R = I) level 0.01552 (|theta| <= 0.125 rad); about 0.42 of the best
level of the same V found by brute-force sampling (0.0263 and 0.0359): the quadratic
multiplier lambda of this degree-4 program is the limit (a degree-6 program, main Gram
164 x 164, took 34 s with SCS and failed the post-check). With m = 2, g = 9.81, I = 0.5,
l = 0.3: Algorithm 1 0.002746, the LQR 0.01126. 7 or 8 solves, 14-23 s of CPU per call
with its checks.

Soundness, independent of the solver
------------------------------------
The solver's answer is only a candidate. (1) V is rounded (P to 10 significant digits) and
rho rounded down to 4 significant digits before the last solve; (2) that solve is
post-checked in float64 (`sos.SOSProgram.post_check`: the recomputed residual of the
identity must fit inside the main Gram matrix's smallest eigenvalue); (3) `falsify`: 10^6
seeded random states of {V <= rho} (a tenth of them on its boundary), dV/dt from the exact
nonlinear model (numeric plant and law, not the polynomial), none may have dV/dt >= 0
outside a ball of radius 1e-9 about hover, none V <= 0; (4) `simulate_set`: 1000 seeded
random states of the set, integrated with DOP853 (rtol 1e-10, atol 1e-12), all must reach
V <= 1e-6 rho. A certificate that fails any of these has ``proved = False``.

Which controllers
-----------------
Certified: Algorithm 1 (any stable poles and plant parameters; the controller's nominal
model may differ from the plant's when hover stays the equilibrium, i.e. in I and l but not
in m g) and the LQR, without actuator limits. No certificate: Algorithms 2 and 3 (their
saturations and the guarded division by cos theta are branches: no polynomial form; a
certificate on the region where the saturations are inactive, multiplied through by
cos theta, is not implemented), the tracking controller's hover hold (not handled here), and
any loop with actuator limits (a saturated thruster is not polynomial).

Against the simulated basin (item 3)
------------------------------------
`compare_slice`: the certified set cut by a basin slice (`BASIN_SLICES`: x-theta on the basin
command's default map x in [-10, 10], theta in [-1.5, 1.5]; y-ydot on y - y_d, ydot in
[-10, 10]; the other states at hover) is the exact ellipse `slice_ellipse` (area pi level /
sqrt(det M), M the 2x2 block of P), compared with the converged grid points x cell area of
`analysis.sweeps.basin` on a 100x100 map, and on a 41x41 zoom over the ellipse (no state
inside it may be classified anything but converged). `box_volume`: the share of 10^6 seeded
uniform states of the stated box `VOLUME_BOX` inside {V <= level} (against the closed form
`ellipsoid_volume`), and the converged share of 2000 of them (`converged_mask`, RK4 on the
exact loop, the basin's criterion). Measured on the paper's vehicle:

============  ==============================  ==============================  =========================
controller    x-theta: certified / converged  y-ydot: certified / converged   6-D box: MC (closed form)
============  ==============================  ==============================  =========================
Algorithm 1   0.006688 / 24.03 = 2.8e-4       0.04900 / 408.1 = 1.2e-4        3.63e-6 +- 1.1e-7 (3.54e-6)
LQR           0.009290 / 48.94 = 1.9e-4       0.06384 / 408.1 = 1.6e-4        8.53e-6 +- 1.7e-7 (8.25e-6)
============  ==============================  ==============================  =========================

Every grid point inside a certified ellipse (505 and 653 for Algorithm 1 on the two slices)
converged; the box converges entirely (share 1 of 2000) and the certified set is 1.1e-3 of
it: the quadratic certificates are small beside the simulated basin.

Design for the largest proved region (item 4)
---------------------------------------------
`optimize_poles`: Algorithm 1 with poles (-a, -a, -b, -b), a <= b on `POLE_GRID` (0.5 .. 2:
decay rate >= 0.5 / s, gains bounded by the largest pole magnitude 2), the measure the volume
of the certified ellipsoid. Measured (CLARABEL, 10 candidates, 447 s wall on 2 shared cores):
the best is (-1, -1, -2, -2), level 0.01355, volume 1.03e-5 (|theta| <= 0.116 rad in the
set), against the paper's (-1, -1, -1, -1): level 0.01103, volume 3.54e-6 (0.105 rad); 2.9 x
the volume. Its cost: x settles (2 %, from x(0) = 1 m) in 5.93 s instead of 8.26 s (faster,
not a cost), the disk margin at (f, tau) alpha 1.118 instead of 1.085 (58.4 deg instead of
57.0), the tau loop's phase margin 69.4 instead of 68.6 deg, but its delay margin 0.200 s
instead of 0.297 s.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from pvtol_design.analysis import sos
from pvtol_design.model.params import PVTOLParams

#: Names of the variables a certificate's polynomial may use (JSON ``variables``).
VARIABLES: tuple[str, ...] = ("x", "xdot", "y_error", "ydot", "theta", "thetadot", "sin_theta", "cos_theta")
#: The state-error variables V is a polynomial of.
STATE_VARIABLES: tuple[str, ...] = VARIABLES[:6]
#: Offered degrees of V (degree 4, by alternation, is not implemented yet).
DEGREES: tuple[int, ...] = (2,)
#: Solvers `certify` accepts (cvxpy names).
SOLVERS: tuple[str, ...] = ("CLARABEL", "SCS")
#: eps of dV/dt <= -eps |e|^2 (the Lyapunov equation uses Q = I, so dV/dt ~ -|e|^2 near hover).
EPSILON = 1e-2
#: Options passed to the solvers (an infeasible level ends early instead of at the default 200).
_SOLVER_OPTIONS = {"CLARABEL": {"max_iter": 60}, "SCS": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 20000}}
_NVARS = 8  # the six errors, s = sin theta, q = cos theta - 1
_THETA, _S, _Q = 4, 6, 7


@dataclass(frozen=True)
class PolynomialLoop:
    """A closed loop as a polynomial vector field in z = (e, s, q) (module docstring).

    Attributes
    ----------
    label : str
    field : tuple of 6 dicts
        d e / dt as polynomials ``{exponents (8,): coefficient}`` in z.
    jacobian : ndarray (6, 6)
        The hover linearization d (de/dt) / d e (with ds/dtheta = 1, dq/dtheta = 0 at 0).
    law : callable
        ``law(state, y_d, p) -> (f, tau)``, the controller's numeric law.
    law_params : ndarray
        Its ``p``.
    plant : PVTOLParams
    """

    label: str
    field: tuple
    jacobian: np.ndarray
    law: Callable
    law_params: np.ndarray
    plant: PVTOLParams

    def rhs(self, errors: np.ndarray) -> np.ndarray:
        """d e / dt of the exact nonlinear loop at errors of shape (6, N) (y_d = 0)."""
        from pvtol_design.model import numeric

        errors = np.asarray(errors, dtype=float)
        inputs = np.asarray(self.law(errors, 0.0, self.law_params), dtype=float)
        return numeric.plant_rhs()(errors, inputs, numeric.param_vector(self.plant))


def _angle_class(sin_sym, cos_sym):
    import sympy as sp

    class _Angle(sp.Symbol):
        """theta whose np.sin / np.cos (numpy calls obj.sin()) are the symbols s, c."""

        def sin(self):
            return sin_sym

        def cos(self):
            return cos_sym

    return _Angle


def polynomial_loop(controller, plant: PVTOLParams = PVTOLParams(), label: str | None = None) -> PolynomialLoop:
    """The closed loop of `controller` on the plant `plant` as a `PolynomialLoop`.

    Raises
    ------
    ValueError
        The controller's law has no polynomial form in (e, sin theta, cos theta) (a branch,
        a saturation, a division), or was not made by `make_controller`.
    """
    import sympy as sp

    from pvtol_design.controllers.algorithms import controller_info, controller_law
    from pvtol_design.model.symbolic import derive_model

    info = controller_info(controller)
    if info is None:
        raise ValueError("the controller was not made by make_controller: its law is unknown")
    name = label or (f"Algorithm {info.algorithm}" if info.algorithm != "lqr" else "LQR")
    law, p = controller_law(controller)
    model = derive_model()
    errors = sp.symbols(STATE_VARIABLES, real=True)
    s, c, q, y_d = sp.symbols("sin_theta cos_theta q y_d", real=True)
    theta = model.states[4]
    angle = _angle_class(s, c)("theta_law", real=True)
    state = [errors[0], errors[1], errors[2] + y_d, errors[3], angle, errors[5]]
    try:
        f_law, tau_law = law(state, y_d, p)
    except (TypeError, AttributeError, ValueError) as exc:
        raise ValueError(f"{name} has no polynomial form in the state, sin theta and cos theta "
                         f"(its law branches: {type(exc).__name__}), so it gets no certificate") from None
    on = dict(zip(model.params, (plant.mass, plant.gravity, plant.inertia, plant.arm_length), strict=False))
    on.update({model.inputs[0]: f_law, model.inputs[1]: tau_law, model.states[2]: errors[2] + y_d})
    trig = {sp.sin(theta): s, sp.cos(theta): c}
    field_z = []
    for expr in model.rhs:
        expr = sp.expand(expr.xreplace(trig).xreplace(on).xreplace({angle: theta}).xreplace({c: q + 1}))
        try:
            if expr.free_symbols - {*errors, s, q}:
                raise sp.PolynomialError("stray symbols")
            poly = sp.Poly(expr, *errors, s, q)
        except sp.PolynomialError:
            raise ValueError(f"{name} has no polynomial form in the state, sin theta and cos theta") from None
        field_z.append({tuple(int(k) for k in mono): float(coef) for mono, coef in poly.as_dict().items()})
    field_z = _at_hover(field_z, name)
    return PolynomialLoop(name, tuple(field_z), _jacobian(field_z), law, np.asarray(p, dtype=float), plant)


def _at_hover(field_z: list, name: str) -> list:
    """The field without its constant terms, which must be rounding only: hover is an
    equilibrium in exact arithmetic exactly when the law's hover thrust is the plant's weight.

    A constant of float rounding (e.g. 2 * 9.81 / 2 - 9.81) is dropped (the SOS identity has
    no constant or linear monomials to match it); one above 1e-9 of the field's largest
    coefficient means the loop's equilibrium is not hover (a nominal m g that differs from
    the plant's) and is refused.
    """
    zero = (0,) * _NVARS
    scale = max(abs(c) for poly in field_z for c in poly.values())
    for poly in field_z:
        if abs(poly.get(zero, 0.0)) > 1e-9 * scale:
            raise ValueError(f"the closed loop of {name} does not rest at hover (its equilibrium is moved, e.g. "
                             "by a nominal m g that is not the plant's): no certificate about hover")
    return [{m: c for m, c in poly.items() if m != zero} for poly in field_z]


def _jacobian(field_z) -> np.ndarray:
    """The linear part of the field in e, with s ~ theta and q ~ 0 (second order)."""
    jac = np.zeros((6, 6))
    for i, poly in enumerate(field_z):
        for mono, coef in poly.items():
            if sum(mono) == 1:
                var = int(np.argmax(mono))
                if var < 6:
                    jac[i, var] += coef
                elif var == _S:
                    jac[i, _THETA] += coef
                # q = cos theta - 1 is second order in theta: no part in the linearization
    return jac


def angle_constraints(theta_bar: float | None = None) -> tuple[sos.Poly, list[sos.Poly]]:
    """h (= 0) and g0..g3 (>= 0) of the module docstring, as polynomials in z; with
    `theta_bar`, also g4 = (theta_bar^2 / 36) theta^4 - (theta - s)^2 >= 0, true where
    |theta| <= theta_bar (|theta - sin theta| <= |theta|^3 / 6)."""

    def mono(**powers):
        exps = [0] * _NVARS
        for key, value in powers.items():
            exps[{"t": _THETA, "s": _S, "q": _Q}[key]] = value
        return tuple(exps)

    h = {mono(s=2): 1.0, mono(q=2): 1.0, mono(q=1): 2.0}
    g0 = {mono(t=2): 1.0, mono(s=2): -1.0}
    g1 = {mono(t=2): 1.0, mono(t=1, s=1): -1.0}
    g2 = {mono(t=1, s=1): 1.0, mono(t=2): -1.0, mono(t=4): 1.0 / 6.0}
    g3 = {mono(q=1): 1.0, mono(t=2): 0.5}
    if theta_bar is None:
        return h, [g0, g1, g2, g3]
    g4 = {mono(t=4): theta_bar**2 / 36.0, mono(t=2): -1.0, mono(t=1, s=1): 2.0, mono(s=2): -1.0}
    return h, [g0, g1, g2, g3, g4]


def quadratic_lyapunov(jacobian: np.ndarray, weight: np.ndarray | None = None) -> np.ndarray:
    """P of A' P + P A = -W (W = I by default), rounded to 10 significant digits.

    Raises
    ------
    ValueError
        If A is not Hurwitz (no quadratic Lyapunov function: the loop is unstable at hover).
    """
    from scipy.linalg import solve_continuous_lyapunov

    eigs = np.linalg.eigvals(jacobian)
    if np.max(eigs.real) >= 0:
        raise ValueError(f"the loop is not stable at hover (largest real part of a pole {np.max(eigs.real):.3g}): "
                         "no Lyapunov certificate")
    weight = np.eye(len(jacobian)) if weight is None else weight
    p_mat = solve_continuous_lyapunov(jacobian.T, -weight)
    p_mat = (p_mat + p_mat.T) / 2
    scale = 10.0 ** np.floor(np.log10(np.max(np.abs(p_mat))))
    p_mat = np.round(p_mat / scale, 9) * scale
    if np.min(np.linalg.eigvalsh(p_mat)) <= 0:  # V > 0 away from hover is P > 0: checked, not assumed
        raise ValueError("the rounded Lyapunov matrix P is not positive definite: the loop is too ill-conditioned")
    return p_mat


def lie_derivative(v_poly: sos.Poly, loop: PolynomialLoop) -> sos.Poly:
    """dV/dt = grad V . field, a polynomial in z (V a polynomial of the errors only)."""
    parts = [sos.poly_mul(sos.poly_diff(v_poly, i), loop.field[i]) for i in range(6)]
    return sos.poly_add(*parts)


def _error_norm() -> sos.Poly:
    return sos.quadratic_poly(np.eye(6), _NVARS)


@dataclass
class LevelProgram:
    """The SOS program of a fixed V with rho a cvxpy Parameter (module docstring)."""

    program: sos.SOSProgram
    problem: object
    rho: object
    lam: object
    extent: float


def level_program(loop: PolynomialLoop, v_poly: sos.Poly, degree: int, extent: float) -> LevelProgram:
    """Build the S-procedure program of `v_poly` (degree 2 or 4) on `loop`.

    The main Gram basis has the monomials of degree 1 .. d (d = 2 for a quadratic V, whose
    dV/dt has degree 3, and 3 for a quartic V): every term of the identity has degree >= 2,
    so no constant appears (lambda has no constant term, sigma_3 none either).

    For conditioning the identity is written in scaled variables z = D w, D the half-widths
    of {V0 <= extent} (V0 the quadratic part of V; s scaled as theta, q as theta^2), and
    divided by the largest coefficient of its target; the rho Parameter is then the level
    divided by `extent`. An identity in w holds exactly when it holds in z.
    """
    cp = sos.require_cvxpy()
    half = 2 if degree == 2 else 3
    p_inv = np.linalg.inv(quadratic_part(_state_poly(v_poly)))
    widths = np.sqrt(extent * np.diag(p_inv))
    scales = np.concatenate([widths, [widths[_THETA], widths[_THETA] ** 2]])
    target = sos.poly_add(lie_derivative(v_poly, loop), _error_norm(), scales=[-1.0, -EPSILON])
    target = sos.poly_scale(target, scales)
    norm = max(abs(c) for c in target.values())
    target = {m: c / norm for m, c in target.items()}
    v_scaled = {m: c / extent for m, c in sos.poly_scale(v_poly, scales).items()}
    prog = sos.SOSProgram(_NVARS, target)
    prog.gram(sos.monomials(_NVARS, range(1, half + 1)), main=True)
    rho = cp.Parameter(nonneg=True, value=1.0)
    lam_basis = sos.monomials(_NVARS, range(1, half + 1 - degree // 2))
    lam = prog.gram(lam_basis, scale=rho)
    prog.gram(lam_basis, {m: -c for m, c in v_scaled.items()}, variable=lam)
    h, gs = angle_constraints(widths[_THETA])   # |theta| <= its half-width at `extent` >= the level
    h = sos.poly_scale(h, scales)
    g0, g1, g2, g3, g4 = (sos.poly_scale(g, scales) for g in gs)
    top = 2 * half
    prog.gram(sos.monomials(_NVARS, range(0, top // 2)), g0)       # deg g0 = 2
    prog.gram(sos.monomials(_NVARS, range(0, top // 2)), g1)       # deg g1 = 2
    prog.gram(sos.monomials(_NVARS, range(0, top // 2 - 1)), g2)   # deg g2 = 4
    prog.gram(sos.monomials(_NVARS, range(1, top // 2)), g3)       # deg g3 = 2, lowest 1
    prog.gram(sos.monomials(_NVARS, range(0, top // 2 - 1)), g4)   # deg g4 = 4
    prog.free(sos.monomials(_NVARS, range(1, top - 1)), h)         # deg h = 2, lowest 1
    return LevelProgram(prog, prog.problem(), rho, lam, extent)


@dataclass
class LevelStep:
    """One solve of the bisection: the level tried, the solver's status, the post-check."""

    rho: float
    status: str
    post_check: sos.PostCheck | None
    seconds: float

    @property
    def feasible(self) -> bool:
        # the post-check recomputes the identity: an "inaccurate" answer that passes it is a proof
        return bool(self.post_check is not None and self.post_check.passed)


def solve_level(level: LevelProgram, rho: float, solver: str) -> LevelStep:
    """Solve the program at `rho` and post-check the answer."""
    cp = sos.require_cvxpy()
    level.rho.value = float(rho) / level.extent
    start = time.perf_counter()
    try:
        level.problem.solve(solver=solver, **_SOLVER_OPTIONS.get(solver, {}))
        status = level.problem.status
    except cp.error.SolverError as exc:
        status = f"solver error: {exc}"
    seconds = time.perf_counter() - start
    check = level.program.post_check() if status in ("optimal", "optimal_inaccurate") else None
    return LevelStep(float(rho), str(status), check, seconds)


def bisect_level(level: LevelProgram, rho_hi: float, solver: str, *, steps: int = 6,
                 span: float = 64.0) -> tuple[float, list[LevelStep]]:
    """The largest rho that `solve_level` proves, by geometric bisection on [rho_hi / span, rho_hi].

    `steps` halvings of log(rho) (rho_hi itself, a sampled bound that the SOS relaxation
    does not reach in practice, is not tried): the answer is within a factor
    span^(2^-steps) (1.067 by default) of the largest provable level below rho_hi, or 0 if
    even rho_hi / span is not proved.
    """
    history: list[LevelStep] = []
    lo, hi = np.log(rho_hi / span), np.log(rho_hi)
    best = 0.0
    for _ in range(steps):
        mid = (lo + hi) / 2
        history.append(solve_level(level, float(np.exp(mid)), solver))
        if history[-1].feasible:
            lo, best = mid, float(np.exp(mid))
        else:
            hi = mid
    if best == 0.0:
        history.append(solve_level(level, rho_hi / span, solver))
        best = rho_hi / span if history[-1].feasible else 0.0
    return best, history


def _state_poly(v_poly: sos.Poly) -> sos.Poly:
    return {mono[:6]: coef for mono, coef in v_poly.items()}


def _lift(v_state: sos.Poly) -> sos.Poly:
    return {tuple(mono) + (0, 0): coef for mono, coef in v_state.items()}


def poly_gradient(v_state: sos.Poly, errors: np.ndarray) -> np.ndarray:
    """grad V at errors (6, N) for V a polynomial of the six errors."""
    return np.stack([sos.poly_eval(sos.poly_diff(v_state, i), errors) for i in range(6)])


def ray_level_bound(v_state: sos.Poly, loop: PolynomialLoop, *, rays: int = 4000, seed: int = 1,
                    radii: int = 200, refine: int = 30) -> float:
    """An upper bound on the best level of V by search: the smallest V at which a sampled ray
    from hover first reaches dV/dt >= 0 on the exact nonlinear loop (a sampled minimum of V
    over {dV/dt >= 0}, so >= the true best level, which is >= any certified level).

    The rays are uniform in the directions of V's quadratic part P (d' P d = 1); each is
    searched on `radii` log-spaced radii up to |theta| <= pi, and the first crossing refined
    by `refine` bisections. With no crossing, V at the largest radius.
    """
    rng = np.random.default_rng(seed)
    p_mat = quadratic_part(v_state)
    u = rng.standard_normal((6, rays))
    dirs = np.linalg.solve(np.linalg.cholesky(p_mat).T, u / np.linalg.norm(u, axis=0))
    r_max = np.pi / np.sqrt(np.linalg.inv(p_mat)[_THETA, _THETA])

    def vdot(r):
        pts = dirs * r
        return np.einsum("ij,ij->j", poly_gradient(v_state, pts), loop.rhs(pts))

    grid = np.geomspace(r_max * 1e-3, r_max, radii)
    hit_at = np.full(rays, np.inf)
    below = np.zeros(rays)
    for r in grid:
        new = np.isinf(hit_at) & (vdot(np.full(rays, r)) >= 0)
        hit_at[new] = r
        below[np.isinf(hit_at)] = r
    hit = np.isfinite(hit_at)
    if not np.any(hit):
        return float(np.max(sos.poly_eval(v_state, dirs * r_max)))
    lo, hi = np.where(hit, below, 0.0), np.where(hit, hit_at, r_max)
    for _ in range(refine):
        mid = (lo + hi) / 2
        up = vdot(mid) >= 0
        hi, lo = np.where(up, mid, hi), np.where(up, lo, mid)
    return float(np.min(sos.poly_eval(v_state, (dirs * hi)[:, hit])))


def quadratic_part(v_state: sos.Poly) -> np.ndarray:
    """The symmetric P of V's degree-2 terms."""
    p_mat = np.zeros((6, 6))
    for mono, coef in v_state.items():
        if sum(mono) == 2:
            idx = [i for i in range(6) for _ in range(mono[i])]
            i, j = idx
            if i == j:
                p_mat[i, i] += coef
            else:
                p_mat[i, j] += coef / 2
                p_mat[j, i] += coef / 2
    return p_mat


def round_down(value: float, digits: int = 4) -> float:
    """`value` > 0 rounded down to `digits` significant digits."""
    if value <= 0:
        return 0.0
    scale = 10.0 ** (np.floor(np.log10(value)) - digits + 1)
    return float(np.floor(value / scale * (1 + 1e-12)) * scale)


def sample_level_set(p_mat: np.ndarray, level: float, n: int, rng, boundary: float = 0.1) -> np.ndarray:
    """n states (6, n) of {e' P e <= level}: uniform in the ellipsoid, a share `boundary` on its surface."""
    chol = np.linalg.cholesky(p_mat)
    u = rng.standard_normal((6, n))
    u /= np.linalg.norm(u, axis=0)
    radius = rng.random(n) ** (1.0 / 6.0)
    radius[: int(boundary * n)] = 1.0
    return np.linalg.solve(chol.T, u * radius) * np.sqrt(level)


@dataclass
class FalsificationResult:
    """`falsify`: samples of the certified set on the exact nonlinear loop."""

    samples: int
    violations: int
    max_vdot: float           # largest dV/dt seen (outside the tiny ball)
    max_vdot_ratio: float     # largest dV/dt / |e|^2 seen
    min_v: float              # smallest V seen
    passed: bool

    def to_dict(self) -> dict:
        return dict(vars(self))


def falsify(p_mat: np.ndarray, level: float, loop: PolynomialLoop, *, samples: int = 10**6, seed: int = 0,
            ball: float = 1e-9, chunk: int = 100_000) -> FalsificationResult:
    """Search {e' P e <= level} for a state with dV/dt >= 0 (outside |e| <= ball) or V <= 0.

    dV/dt = 2 e' P f(e) with f the exact nonlinear loop (`PolynomialLoop.rhs`: the numeric
    plant and law, not the polynomial field the SOS program used).
    """
    rng = np.random.default_rng(seed)
    bad, max_vdot, max_ratio, min_v, done = 0, -np.inf, -np.inf, np.inf, 0
    while done < samples:
        n = min(chunk, samples - done)
        pts = sample_level_set(p_mat, level, n, rng)
        norm2 = np.sum(pts**2, axis=0)
        keep = norm2 > ball**2
        pts, norm2 = pts[:, keep], norm2[keep]
        values = np.einsum("ij,ik,kj->j", pts, p_mat, pts)
        vdot = 2.0 * np.einsum("ij,ik,kj->j", pts, p_mat, loop.rhs(pts))
        bad += int(np.sum(vdot >= 0) + np.sum(values <= 0))
        max_vdot = max(max_vdot, float(np.max(vdot)))
        max_ratio = max(max_ratio, float(np.max(vdot / norm2)))
        min_v = min(min_v, float(np.min(values)))
        done += n
    return FalsificationResult(samples, bad, max_vdot, max_ratio, min_v, bad == 0)


@dataclass
class SimulationResult:
    """`simulate_set`: trajectories from random states of the certified set."""

    runs: int
    converged: int
    worst_final_ratio: float  # largest V(e(T)) / level
    t_final: float
    monotone: bool            # V never increased along any output sample (relative 1e-9)
    passed: bool

    def to_dict(self) -> dict:
        return dict(vars(self))


def simulate_set(p_mat: np.ndarray, level: float, loop: PolynomialLoop, *, runs: int = 1000, seed: int = 2,
                 batch: int = 100, tol: float = 1e-6) -> SimulationResult:
    """Simulate `runs` seeded states of {e' P e <= level} (DOP853, rtol 1e-10, atol 1e-12) in
    batches of `batch` trajectories integrated as one stacked system; converged means
    V(e(T)) <= tol * level, with T = 30 / (the slowest pole's decay rate)."""
    from scipy.integrate import solve_ivp

    rate = -float(np.max(np.linalg.eigvals(loop.jacobian).real))
    t_final = 30.0 / rate
    rng = np.random.default_rng(seed)
    start = sample_level_set(p_mat, level, runs, rng, boundary=0.5)
    converged, worst, monotone = 0, 0.0, True
    for first in range(0, runs, batch):
        block = start[:, first:first + batch]
        m = block.shape[1]

        def rhs(_t, y, m=m):
            return loop.rhs(y.reshape(6, m)).reshape(-1)

        sol = solve_ivp(rhs, (0.0, t_final), block.reshape(-1), method="DOP853", rtol=1e-10, atol=1e-12,
                        t_eval=np.linspace(0.0, t_final, 301))
        traj = sol.y.reshape(6, m, -1)
        values = np.einsum("itk,ij,jtk->tk", traj, p_mat, traj)
        ratio = values[:, -1] / level
        converged += int(np.sum(ratio <= tol)) if sol.success else 0
        worst = max(worst, float(np.max(ratio)))
        monotone &= bool(np.all(np.diff(values, axis=1) <= 1e-9 * level))
    return SimulationResult(runs, converged, worst, t_final, monotone, converged == runs and monotone)


@dataclass
class Certificate:
    """A Lyapunov certificate {V <= level} of a closed loop, and how it was checked.

    ``proved`` is True only when the SOS program at the rounded level was solved, passed
    the post-check, and (unless ``check=False`` was asked, then ``proved`` is False and
    ``status`` says "not checked") the falsification search and the simulations passed.
    """

    controller: str
    degree: int
    terms: sos.Poly            # V as {exponents over STATE_VARIABLES: coefficient}
    level: float
    proved: bool
    status: str
    solver: str
    solve_time: float          # solver wall time summed over the bisection [s]
    total_time: float          # the whole `certify` call [s]
    ray_bound: float           # `ray_level_bound` (the bisection's upper end)
    theta_max: float           # largest |theta| in {V <= level} [rad]
    steps: list = field(default_factory=list, repr=False)
    post_check: sos.PostCheck | None = None
    falsification: FalsificationResult | None = None
    simulation: SimulationResult | None = None

    @property
    def p_matrix(self) -> np.ndarray:
        return quadratic_part(self.terms)

    def value(self, errors) -> np.ndarray:
        """V at errors of shape (6,) or (6, N)."""
        errors = np.asarray(errors, dtype=float)
        return sos.poly_eval(self.terms, errors.reshape(6, -1)).reshape(errors.shape[1:])

    def to_dict(self) -> dict:
        """Plain values for JSON (keys: certificate, proved, status, check, solver, ...)."""
        terms = [[float(c), [int(k) for k in m]] for m, c in sorted(self.terms.items(), reverse=True)]
        post = None if self.post_check is None else {
            "passed": bool(self.post_check.passed), "residual": float(self.post_check.residual),
            "min_eig_main_gram": float(self.post_check.min_eig_main), "gram_size": self.post_check.size_main}
        return {
            "controller": self.controller,
            "degree": self.degree,
            "certificate": {"variables": list(STATE_VARIABLES), "terms": terms, "level": self.level},
            "proved": self.proved,
            "status": self.status,
            "check": {
                "post_check": post,
                "falsification": None if self.falsification is None else _plain(self.falsification.to_dict()),
                "simulation": None if self.simulation is None else _plain(self.simulation.to_dict()),
            },
            "theta_max": self.theta_max,
            "ray_bound": self.ray_bound,
            "solver": self.solver,
            "solve_time": self.solve_time,
            "total_time": self.total_time,
            "bisection": [{"level": s.rho, "status": s.status, "proved": s.feasible} for s in self.steps],
        }


def _plain(values: dict) -> dict:
    return {k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v) if isinstance(v, float) else v)
            for k, v in values.items()}


def _check_options(degree, solver, samples, runs) -> str:
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or degree not in DEGREES:
        offered = ", ".join(str(d) for d in DEGREES)
        raise ValueError(f"degree {degree!r} is not offered (offered: {offered}; degree 4 is not implemented yet)")
    if not isinstance(solver, str) or solver.upper() not in SOLVERS:
        raise ValueError(f"solver {solver!r} is not one of {', '.join(SOLVERS)}")
    for name, value in (("samples", samples), ("runs", runs)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    sos.require_cvxpy(solver.upper())
    return solver.upper()


def _final_solve(level_prog: LevelProgram, rho: float, solver: str, steps: list, tries: int = 4):
    """Solve at rho rounded down (4 digits), then at 0.9, 0.81, ... of it if that answer fails
    the post-check (an interior-point answer near the edge can be inaccurate); steps are appended."""
    final = None
    for k in range(tries if rho > 0 else 0):
        level = round_down(rho * 0.9**k)
        final = solve_level(level_prog, level, solver)
        steps.append(final)
        if final.feasible:
            return level, final
    return (round_down(rho * 0.9 ** (tries - 1)) if rho > 0 else 0.0), final


def certify(controller, plant: PVTOLParams = PVTOLParams(), *, degree: int = 2, solver: str = "CLARABEL",
            check: bool = True, samples: int = 10**6, runs: int = 1000, seed: int = 0) -> Certificate:
    """The largest proved region of attraction {V <= level} of `controller` on `plant`.

    Parameters
    ----------
    controller : control.NonlinearIOSystem
        A block of `make_controller` whose law is polynomial in (state, sin, cos theta):
        Algorithm 1 or the LQR.
    plant : PVTOLParams
        The vehicle (the controller keeps its own nominal model).
    degree : int
        Degree of V (`DEGREES`).
    solver : str
        "CLARABEL" (default) or "SCS".
    check : bool
        Run the falsification search (`samples` states) and the simulations (`runs`).
    seed : int
        Seed of the samples (the simulations use seed + 2).

    Raises
    ------
    ValueError
        A law with no polynomial form, a loop unstable at hover, a degree not offered, a
        solver not installed (or cvxpy missing).
    """
    start = time.perf_counter()
    solver = _check_options(degree, solver, samples, runs)
    if not isinstance(plant, PVTOLParams):
        raise TypeError(f"plant must be a PVTOLParams, got {type(plant).__name__}")
    loop = polynomial_loop(controller, plant)
    try:
        with np.errstate(over="raise", invalid="raise"):
            p_mat = quadratic_lyapunov(loop.jacobian)
            v_poly = sos.quadratic_poly(p_mat, _NVARS)
            hi = ray_level_bound(_state_poly(v_poly), loop)
    except (np.linalg.LinAlgError, FloatingPointError) as exc:
        raise ValueError(f"{loop.label} on this plant is out of the numeric range of the certificate ({exc})") from None
    level_prog = level_program(loop, v_poly, degree, hi)
    rho, steps = bisect_level(level_prog, hi, solver)
    level, final = _final_solve(level_prog, rho, solver, steps)
    solve_time = sum(s.seconds for s in steps)
    theta_max = float(np.sqrt(level * np.linalg.inv(p_mat)[_THETA, _THETA]))
    if theta_max > np.sqrt(hi * np.linalg.inv(p_mat)[_THETA, _THETA]):  # g4's bound theta_bar
        final = None
    cert = Certificate(loop.label, degree, _state_poly(v_poly), level, False, "", solver, solve_time, 0.0, hi,
                       theta_max, steps, None if final is None else final.post_check)
    if final is None or not final.feasible:
        cert.status = "failed: no level proved by the SOS program" if final is None else \
            f"failed: the SOS program at the rounded level did not pass ({final.status})"
    elif not check:
        cert.status = "candidate: SOS proof post-checked, falsification and simulations not run"
    else:
        cert.falsification = falsify(p_mat, level, loop, samples=samples, seed=seed)
        cert.simulation = simulate_set(p_mat, level, loop, runs=runs, seed=seed + 2)
        cert.proved = bool(cert.falsification.passed and cert.simulation.passed)
        cert.status = "proved" if cert.proved else "failed: the falsification search or the simulations found a counterexample"
    cert.total_time = time.perf_counter() - start
    return cert


# ----------------------------------------------------------------------------------------
# Item 3: the certified set against the simulated basin
#
# The basin maps of `analysis.sweeps.basin` vary two initial states with the others at hover
# (y = y_d). The certified set {e' P e <= level} cut by such a slice is the ellipse
# {u' M u <= level}, M the 2x2 block of P on the two varied errors (the other errors are 0):
# its area is pi level / sqrt(det M), its semi-axes sqrt(level / eig M).

#: Basin slices compared with a certificate: name -> (the two varied states, their ranges).
#: x-theta is the basin command's default map; y-ydot is centred on y_d (ranges in y - y_d).
BASIN_SLICES: dict[str, tuple[tuple[str, str], tuple[tuple[float, float], tuple[float, float]]]] = {
    "x-theta": (("x", "theta"), ((-10.0, 10.0), (-1.5, 1.5))),
    "y-ydot": (("y", "ydot"), ((-10.0, 10.0), (-10.0, 10.0))),
}
#: Index of each basin state name in the error vector e (y -> y_error).
_ERROR_INDEX = {"x": 0, "xdot": 1, "y": 2, "ydot": 3, "theta": 4, "thetadot": 5}
#: The stated 6-D box of the Monte Carlo volume: half-widths of e (x, xdot, y_error, ydot [m, m/s],
#: theta [rad], thetadot [rad/s]). It holds the certified sets of Algorithm 1 and the LQR at the
#: paper's tuning (their half-widths are at most 0.125 and 0.201), tight enough that 10^6 samples
#: put ~10^3 in them (a standard error of ~3 %).
VOLUME_BOX: tuple[float, ...] = (0.15, 0.25, 0.15, 0.25, 0.15, 0.25)


@dataclass(frozen=True)
class SliceEllipse:
    """{u' M u <= level} of the two errors `names` (the certified set on a basin slice)."""

    names: tuple[str, str]
    matrix: np.ndarray  # M (2x2)
    level: float

    @property
    def semi_axes(self) -> np.ndarray:
        return np.sqrt(self.level / np.linalg.eigvalsh(self.matrix))

    @property
    def area(self) -> float:
        """pi a b from the semi-axes."""
        a, b = self.semi_axes
        return float(np.pi * a * b)

    @property
    def half_widths(self) -> np.ndarray:
        """Half-widths of the bounding box: sqrt(level (M^-1)_ii)."""
        return np.sqrt(self.level * np.diag(np.linalg.inv(self.matrix)))

    def contains(self, u, v) -> np.ndarray:
        u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
        m = self.matrix
        return m[0, 0] * u * u + 2 * m[0, 1] * u * v + m[1, 1] * v * v <= self.level

    def contour(self, n: int = 361) -> np.ndarray:
        """n points (2, n) of the boundary, u = sqrt(level) L^-T (cos t, sin t), M = L L'."""
        t = np.linspace(0.0, 2 * np.pi, n)
        chol = np.linalg.cholesky(self.matrix)
        return np.linalg.solve(chol.T, np.stack([np.cos(t), np.sin(t)])) * np.sqrt(self.level)


def slice_ellipse(p_mat: np.ndarray, level: float, names: tuple[str, str]) -> SliceEllipse:
    """The certified set {e' P e <= level} on the slice of `names` (others at hover)."""
    for name in names:
        if name not in _ERROR_INDEX:
            raise ValueError(f"unknown state {name!r}: choose from {', '.join(_ERROR_INDEX)}")
    idx = [_ERROR_INDEX[n] for n in names]
    if idx[0] == idx[1]:
        raise ValueError(f"the slice names {names[0]} twice")
    return SliceEllipse(tuple(names), np.asarray(p_mat, dtype=float)[np.ix_(idx, idx)].copy(), float(level))


@dataclass
class SliceComparison:
    """The certified ellipse of a slice against the simulated basin.

    Two basins: ``basin`` on the slice's map (`BASIN_SLICES` ranges, for the areas and the
    share) and ``zoom`` on 1.25 x the ellipse's bounding box (a fine grid over the certified
    set, for the check that no state inside it is one the basin does not call converged);
    the ``inside_*`` counts are over both grids.
    """

    slice: str
    ellipse: SliceEllipse
    basin: object              # analysis.sweeps.BasinResult (y in absolute altitude)
    zoom: object               # analysis.sweeps.BasinResult over the ellipse
    y_d: float
    certified_area: float      # exact ellipse area
    converged_area: float      # converged grid points of ``basin`` x cell area
    share: float               # certified_area / converged_area
    inside_points: int         # grid points inside the ellipse
    inside_not_converged: int  # of them, not classified converged
    inside_diverged: int       # of them, classified diverged (must be 0)

    def to_dict(self) -> dict:
        return {"slice": self.slice, "states": list(self.ellipse.names), "certified_area": self.certified_area,
                "converged_area": self.converged_area, "share": self.share, "inside_points": self.inside_points,
                "inside_not_converged": self.inside_not_converged, "inside_diverged": self.inside_diverged,
                "grid": list(self.basin.outcome.shape), "zoom_grid": list(self.zoom.outcome.shape),
                "ranges": [[float(v[0]), float(v[-1])] for v in self.basin.values],
                "zoom_ranges": [[float(v[0]), float(v[-1])] for v in self.zoom.values]}


def _slice_basin(controller, plant, ellipse: SliceEllipse, ranges, grid, y_d, options):
    """The basin over `ranges` (in errors) and, per grid point, inside / converged / diverged."""
    from pvtol_design.analysis.sweeps import CONVERGED, DIVERGED, basin

    offset = [y_d if n == "y" else 0.0 for n in ellipse.names]  # basin axes are absolute states
    vary = {n: (lo + o, hi + o) for n, (lo, hi), o in zip(ellipse.names, ranges, offset, strict=False)}
    result = basin(controller, vary=vary, grid=grid, y_d=y_d, params=plant, **options)
    u, v = np.meshgrid(result.values[0] - offset[0], result.values[1] - offset[1], indexing="ij")
    return result, ellipse.contains(u, v), result.outcome == CONVERGED, result.outcome == DIVERGED


def compare_slice(cert: "Certificate", controller, plant: PVTOLParams = PVTOLParams(), *, slice_name: str = "x-theta",
                  ranges=None, grid: tuple[int, int] = (100, 100), zoom_grid: tuple[int, int] = (41, 41),
                  y_d: float = 1.0, **basin_options) -> SliceComparison:
    """Run the basin of `controller` on a slice (`BASIN_SLICES`, or `ranges` in errors) and
    on a zoom over the certified ellipse, and compare (`SliceComparison`). `basin_options`
    go to `analysis.sweeps.basin` (the controller keeps its own nominal model)."""
    if slice_name not in BASIN_SLICES:
        raise ValueError(f"unknown slice {slice_name!r}: choose from {', '.join(BASIN_SLICES)}")
    names, default = BASIN_SLICES[slice_name]
    ellipse = slice_ellipse(cert.p_matrix, cert.level, names)
    result, inside, conv, div = _slice_basin(controller, plant, ellipse, default if ranges is None else ranges,
                                             grid, y_d, basin_options)
    zoom_ranges = [(-1.25 * h, 1.25 * h) for h in ellipse.half_widths]
    zoom, z_inside, z_conv, z_div = _slice_basin(controller, plant, ellipse, zoom_ranges, zoom_grid, y_d, basin_options)
    cell = np.ptp(result.values[0]) / (grid[0] - 1) * np.ptp(result.values[1]) / (grid[1] - 1)
    converged_area = float(np.sum(conv) * cell)
    return SliceComparison(slice_name, ellipse, result, zoom, y_d, ellipse.area, converged_area,
                           ellipse.area / converged_area if converged_area > 0 else float("inf"),
                           int(np.sum(inside) + np.sum(z_inside)),
                           int(np.sum(inside & ~conv) + np.sum(z_inside & ~z_conv)),
                           int(np.sum(inside & div) + np.sum(z_inside & z_div)))


def ellipsoid_volume(p_mat: np.ndarray, level: float) -> float:
    """Closed-form volume of {e' P e <= level} in 6-D: pi^3 / 6 / sqrt(det(P / level))."""
    return float(np.pi**3 / 6.0 / np.sqrt(np.linalg.det(np.asarray(p_mat) / level)))


@dataclass
class BoxVolume:
    """Monte Carlo volume of the certified set in a 6-D box, and the box's converged share."""

    box: tuple                 # half-widths of e
    samples: int
    volume: float              # box volume x share of samples with V <= level
    std_error: float           # box volume x sqrt(p (1 - p) / samples)
    closed_form: float | None  # `ellipsoid_volume` when the ellipsoid lies inside the box, else None
    box_volume: float
    certified_share: float     # of the box
    flights: int               # box samples simulated
    converged_share: float     # of them, converged (`converged_mask`)
    certified_of_converged: float  # certified_share / converged_share

    def to_dict(self) -> dict:
        return _plain({k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(self).items()})


def converged_mask(loop: PolynomialLoop, start: np.ndarray, *, t_final: float = 30.0, dt: float = 0.01,
                   converge_tol: float = 1e-3, state_bound: float = 1e4) -> np.ndarray:
    """Which of the states `start` (6, N) reach hover on the exact loop: classical RK4 with
    step `dt` to `t_final`; converged means every |e_i(T)| <= converge_tol (the basin's
    criterion), a run leaving |theta| <= pi or |e_i| <= state_bound stops as diverged."""
    state = np.array(start, dtype=float)
    alive = np.ones(state.shape[1], dtype=bool)
    for _ in range(int(round(t_final / dt))):
        z = state[:, alive]
        k1 = loop.rhs(z)
        k2 = loop.rhs(z + dt / 2 * k1)
        k3 = loop.rhs(z + dt / 2 * k2)
        k4 = loop.rhs(z + dt * k3)
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        state[:, alive] = z
        ok = np.all(np.isfinite(z), axis=0) & (np.abs(z[_THETA]) <= np.pi) & np.all(np.abs(z) <= state_bound, axis=0)
        alive[np.flatnonzero(alive)[~ok]] = False
    return alive & np.all(np.abs(state) <= converge_tol, axis=0)


def box_volume(cert: "Certificate", loop: PolynomialLoop, box=VOLUME_BOX, *, samples: int = 10**6,
               flights: int = 2000, seed: int = 5) -> BoxVolume:
    """Seeded uniform samples of the box |e_i| <= box_i: the certified set's volume (share
    with V <= level) and, on the first `flights` of them, the share that converges."""
    box = tuple(float(b) for b in box)
    if len(box) != 6 or min(box) <= 0:
        raise ValueError(f"the box needs 6 positive half-widths, got {box}")
    rng = np.random.default_rng(seed)
    pts = (2 * rng.random((6, samples)) - 1) * np.asarray(box)[:, None]
    inside = np.einsum("ij,ik,kj->j", pts, cert.p_matrix, pts) <= cert.level
    share = float(np.mean(inside))
    vol_box = float(np.prod(2 * np.asarray(box)))
    half = np.sqrt(cert.level * np.diag(np.linalg.inv(cert.p_matrix)))
    closed = ellipsoid_volume(cert.p_matrix, cert.level) if np.all(half <= box) else None
    conv = float(np.mean(converged_mask(loop, pts[:, :flights]))) if flights else float("nan")
    of_conv = float(np.mean(inside[:flights]) / conv) if flights and conv > 0 else float("nan")
    return BoxVolume(box, samples, vol_box * share, vol_box * np.sqrt(share * (1 - share) / samples), closed,
                     vol_box, share, flights, conv, of_conv)


# ----------------------------------------------------------------------------------------
# Item 4: Algorithm 1's poles chosen for the largest proved region
#
# The designs are Algorithm 1 with real poles (-a, -a, -b, -b) (eqs 21-25: the theta-x chain
# of eq 23), a and b on a grid in [0.5, 2] (a required decay rate of 0.5 / s; the largest
# pole magnitude 2 bounds the gains, k1 = a^2 b^2 <= 16). The size measure is the volume of
# the certified ellipsoid {e' P e <= level} (`ellipsoid_volume`, in m^2 (m/s)^2 rad (rad/s)):
# every design's V comes from its own Lyapunov equation, so the volume, not the level,
# compares them. Each candidate is certified without the checks; the best is then certified
# again with them (10^6 falsification samples, 1000 flights) and reported only if proved.

#: Pole magnitudes of the grid (a and b of -a, -a, -b, -b).
POLE_GRID: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0)


@dataclass
class Design:
    """One candidate of `optimize_poles`."""

    poles: tuple
    certificate: Certificate
    volume: float            # of the certified set (0 when nothing was proved)
    settling_time: float     # 2 % settling of x from x(0) = `SETTLE_X0` on the exact loop [s]
    margins: dict            # disk margin at (f, tau), phase / delay margins at tau
    loop_poles: tuple = ()   # eigenvalues of the certified loop's hover linearization

    def to_dict(self) -> dict:
        return {"poles": list(self.poles), "level": self.certificate.level, "proved": self.certificate.proved,
                "status": self.certificate.status, "volume": self.volume, "theta_max": self.certificate.theta_max,
                "settling_time": self.settling_time, "margins": self.margins,
                "solve_time": self.certificate.solve_time, "total_time": self.certificate.total_time}


#: The step of the settling time: x(0) = 1 m, all else at hover.
SETTLE_X0 = 1.0


def settling_time(loop: PolynomialLoop, *, t_final: float = 60.0, band: float = 0.02) -> float:
    """Last time |x(t)| > band * SETTLE_X0 from x(0) = SETTLE_X0 (DOP853, rtol 1e-9)."""
    from scipy.integrate import solve_ivp

    t = np.linspace(0.0, t_final, 6001)
    sol = solve_ivp(lambda _t, e: loop.rhs(e.reshape(6, 1)).ravel(), (0.0, t_final),
                    [SETTLE_X0, 0, 0, 0, 0, 0], method="DOP853", rtol=1e-9, atol=1e-12, t_eval=t)
    outside = np.flatnonzero(np.abs(sol.y[0]) > band * SETTLE_X0)
    return float(t[min(outside[-1] + 1, t.size - 1)]) if outside.size else 0.0


def _design_margins(controller, plant) -> dict:
    from pvtol_design.analysis.margins import hover_margins

    m = hover_margins(controller, params=plant)
    tau = next(x for x in m.inputs if x.channel == "tau")
    disk = m.input_disk
    return {"disk_alpha": float(disk.alpha), "disk_phase": float(disk.phase), "tau_phase": float(tau.phase),
            "tau_delay": float(tau.delay)}


def pole_design(a: float, b: float, plant: PVTOLParams = PVTOLParams(), *, check: bool = False,
                solver: str = "CLARABEL", samples: int = 10**6, runs: int = 1000) -> Design:
    """Certify Algorithm 1 with poles (-a, -a, -b, -b) and measure its settling time and margins."""
    from pvtol_design.controllers.algorithms import make_controller

    poles = (-a, -a, -b, -b)
    ctrl = make_controller(1, params=plant, poles=poles)
    cert = certify(ctrl, plant, solver=solver, check=check, samples=samples, runs=runs)
    ok = cert.proved or (not check and cert.status.startswith("candidate"))
    volume = ellipsoid_volume(cert.p_matrix, cert.level) if ok and cert.level > 0 else 0.0
    loop = polynomial_loop(ctrl, plant)
    return Design(poles, cert, volume, settling_time(loop), _design_margins(ctrl, plant),
                  tuple(complex(z) for z in np.linalg.eigvals(loop.jacobian)))


@dataclass
class PoleSearch:
    """`optimize_poles`: every candidate, the paper's design and the best one (checked)."""

    candidates: list
    paper: Design
    best: Design
    seconds: float

    def to_dict(self) -> dict:
        return {"measure": "volume of the certified ellipsoid {V <= level}", "grid": "poles -a,-a,-b,-b",
                "paper": self.paper.to_dict(), "best": self.best.to_dict(),
                "candidates": [d.to_dict() for d in self.candidates], "seconds": self.seconds}


def optimize_poles(plant: PVTOLParams = PVTOLParams(), grid=POLE_GRID, *, solver: str = "CLARABEL",
                   samples: int = 10**6, runs: int = 1000) -> PoleSearch:
    """Search (-a, -a, -b, -b), a <= b on `grid`, for the largest certified volume.

    The candidates are certified without the checks; the best by volume is certified again
    with them (falsification and flights), and so is the paper's (-1, -1, -1, -1); if the
    best fails its check the next is tried, so the reported best is always proved.
    """
    start = time.perf_counter()
    grid = sorted({float(g) for g in grid} | {1.0})
    if min(grid) <= 0:
        raise ValueError(f"the pole magnitudes must be positive, got {grid}")
    candidates = [pole_design(a, b, plant, solver=solver) for i, a in enumerate(grid) for b in grid[i:]]
    checked = dict(samples=samples, runs=runs, solver=solver, check=True)
    paper = pole_design(1.0, 1.0, plant, **checked)
    best = paper
    for cand in sorted(candidates, key=lambda d: -d.volume):
        if cand.volume <= paper.volume:
            break
        full = pole_design(-cand.poles[0], -cand.poles[2], plant, **checked)
        if full.certificate.proved:
            best = full
            break
    return PoleSearch(candidates, paper, best, time.perf_counter() - start)

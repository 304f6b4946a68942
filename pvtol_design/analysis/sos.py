"""A small sums-of-squares (SOS) toolkit on top of cvxpy: monomial bases, Gram matrices and
coefficient matching (issue 19).

A polynomial is a dict ``{exponents: coefficient}`` (exponents a tuple of ints, one per
variable). An `SOSProgram` holds one polynomial identity

    target(z) = sum_k scale_k * block_k(z)

where each block is a Gram form ``b(z)' X b(z) * g(z)`` (X positive semidefinite: an SOS
polynomial times a fixed polynomial g) or a free polynomial ``c' b(z) * g(z)``, and `scale_k`
is 1 or a `cvxpy.Parameter`. The identity is imposed coefficient by coefficient (one sparse
linear map per block). `SOSProgram.post_check` checks a solution without trusting the solver:
the multipliers' Gram matrices are projected onto the PSD cone, the residual of the identity
is recomputed in float64, and it is accepted only if the main Gram matrix's smallest
eigenvalue exceeds N * max|residual| (N its size; the residual, spread over the Gram
entries, is then a perturbation of spectral norm < lambda_min: Loefberg, "Pre- and
post-processing sum-of-squares programs in practice", IEEE TAC 2009), and every residual
monomial is a product of two basis monomials.

cvxpy is imported lazily (`require_cvxpy`): it is an optional dependency.
"""

from __future__ import annotations

import importlib.util
import itertools
from dataclasses import dataclass, field

import numpy as np

Poly = dict  # {tuple[int, ...]: float}


def require_cvxpy(solver: str | None = None):
    """Import cvxpy (and check `solver` is installed); `ValueError` with one line if not."""
    if importlib.util.find_spec("cvxpy") is None:
        raise ValueError("certificates need cvxpy, which is not installed (pip install cvxpy clarabel)")
    import cvxpy as cp

    if solver is not None and solver.upper() not in cp.installed_solvers():
        raise ValueError(f"solver {solver} is not installed (installed: {', '.join(cp.installed_solvers())})")
    return cp


def monomials(nvars: int, degrees) -> list[tuple[int, ...]]:
    """All exponent tuples of `nvars` variables whose total degree is in `degrees`, graded."""
    out = []
    for deg in sorted(set(degrees)):
        for combo in itertools.combinations_with_replacement(range(nvars), deg):
            exps = [0] * nvars
            for i in combo:
                exps[i] += 1
            out.append(tuple(exps))
    return out


def add_exps(a, b):
    return tuple(i + j for i, j in zip(a, b, strict=False))


def poly_add(*polys: Poly, scales=None) -> Poly:
    """sum_k scales[k] * polys[k]."""
    out: Poly = {}
    scales = scales or [1.0] * len(polys)
    for poly, scale in zip(polys, scales, strict=False):
        for mono, coef in poly.items():
            out[mono] = out.get(mono, 0.0) + scale * coef
    return out


def poly_mul(a: Poly, b: Poly) -> Poly:
    out: Poly = {}
    for ma, ca in a.items():
        for mb, cb in b.items():
            mono = add_exps(ma, mb)
            out[mono] = out.get(mono, 0.0) + ca * cb
    return out


def poly_diff(poly: Poly, var: int) -> Poly:
    """d poly / d z_var."""
    out: Poly = {}
    for mono, coef in poly.items():
        if mono[var]:
            lower = list(mono)
            lower[var] -= 1
            out[tuple(lower)] = out.get(tuple(lower), 0.0) + coef * mono[var]
    return out


def poly_eval(poly: Poly, points: np.ndarray) -> np.ndarray:
    """Values at `points` of shape (nvars, N)."""
    points = np.asarray(points, dtype=float)
    total = np.zeros(points.shape[1:])
    for mono, coef in poly.items():
        term = np.full(points.shape[1:], float(coef))
        for i, k in enumerate(mono):
            if k:
                term = term * points[i] ** k
        total = total + term
    return total


def poly_scale(poly: Poly, scales) -> Poly:
    """poly(D z) for D = diag(scales): each coefficient times prod scales_i^alpha_i."""
    scales = np.asarray(scales, dtype=float)
    return {mono: coef * float(np.prod(scales ** np.asarray(mono))) for mono, coef in poly.items()}


def quadratic_poly(matrix: np.ndarray, nvars: int | None = None) -> Poly:
    """z' M z for the first len(M) of `nvars` variables."""
    n = len(matrix)
    nvars = nvars or n
    out: Poly = {}
    for i in range(n):
        for j in range(n):
            if matrix[i, j] != 0.0:
                mono = [0] * nvars
                mono[i] += 1
                mono[j] += 1
                out[tuple(mono)] = out.get(tuple(mono), 0.0) + float(matrix[i, j])
    return out


@dataclass
class _Block:
    kind: str  # "gram" or "free"
    basis: list
    multiplier: Poly
    variable: object
    entries: list  # (monomial, column, value)
    scale: object = None
    main: bool = False


@dataclass
class PostCheck:
    """The outcome of `SOSProgram.post_check`."""

    passed: bool
    residual: float
    min_eig_main: float
    size_main: int
    reason: str = ""


@dataclass
class SOSProgram:
    """One polynomial identity target = sum of blocks, to be solved with cvxpy (module docstring)."""

    nvars: int
    target: Poly
    blocks: list = field(default_factory=list)
    extra_constraints: list = field(default_factory=list)

    def gram(self, basis, multiplier: Poly | None = None, *, scale=None, main: bool = False, variable=None):
        """Add ``b' X b * multiplier`` with X PSD; return X (a cvxpy Variable).

        Pass the `variable` of an earlier block (same basis) to reuse it: ``X (rho - V)`` is
        two blocks, ``X * 1`` scaled by the parameter rho and ``X * (-V)``.
        """
        cp = require_cvxpy()
        size = len(basis)
        multiplier = multiplier or {(0,) * self.nvars: 1.0}
        var = variable
        if var is None:
            var = cp.Variable((size, size), PSD=True) if size > 1 else cp.Variable((1, 1), nonneg=True)
        entries = [
            (add_exps(add_exps(basis[i], basis[j]), mono), i + j * size, coef)
            for i in range(size) for j in range(size) for mono, coef in multiplier.items()
        ]
        self.blocks.append(_Block("gram", list(basis), multiplier, var, entries, scale, main))
        return var

    def free(self, basis, multiplier: Poly, *, scale=None):
        """Add ``c' b * multiplier`` with free coefficients c; return c (a cvxpy Variable)."""
        cp = require_cvxpy()
        var = cp.Variable(len(basis))
        entries = [(add_exps(b, mono), k, coef) for k, b in enumerate(basis) for mono, coef in multiplier.items()]
        self.blocks.append(_Block("free", list(basis), multiplier, var, entries, scale))
        return var

    def _rows(self) -> dict:
        monos = set(self.target)
        for block in self.blocks:
            monos.update(entry[0] for entry in block.entries)
        return {mono: k for k, mono in enumerate(sorted(monos))}

    def _matrix(self, block, rows):
        from scipy import sparse

        r, c, v = zip(*((rows[m], col, val) for m, col, val in block.entries), strict=False)
        width = block.variable.size
        return sparse.csr_matrix((v, (r, c)), shape=(len(rows), width))

    def problem(self, objective=None):
        """The cvxpy Problem (feasibility unless `objective` is given)."""
        cp = require_cvxpy()
        rows = self._rows()
        lhs = 0
        for block in self.blocks:
            term = self._matrix(block, rows) @ cp.vec(block.variable, order="F")
            lhs = lhs + (term if block.scale is None else block.scale * term)
        rhs = np.zeros(len(rows))
        for mono, coef in self.target.items():
            rhs[rows[mono]] = coef
        constraints = [lhs == rhs, *self.extra_constraints]
        return cp.Problem(objective or cp.Minimize(0), constraints)

    def post_check(self) -> PostCheck:
        """Check the solved identity in float64, not trusting the solver (module docstring)."""
        residual = dict(self.target)
        main = None
        for block in self.blocks:
            value = np.asarray(block.variable.value, dtype=float)
            if block.kind == "gram" and not block.main:
                value = _psd_part(value)
            if block.main:
                main = block
            scale = 1.0 if block.scale is None else float(block.scale.value)
            flat = value.reshape(-1, order="F")
            for mono, col, coef in block.entries:
                residual[mono] = residual.get(mono, 0.0) - scale * coef * flat[col]
        gram = np.asarray(main.variable.value, dtype=float)
        gram = (gram + gram.T) / 2
        min_eig = float(np.linalg.eigvalsh(gram)[0]) if gram.size else 0.0
        worst = max((abs(v) for v in residual.values()), default=0.0)
        products = {add_exps(a, b) for a in main.basis for b in main.basis}
        stray = [m for m, v in residual.items() if m not in products and v != 0.0]
        if stray:
            return PostCheck(False, worst, min_eig, len(main.basis), f"residual on monomial {stray[0]} outside the basis")
        passed = bool(min_eig > len(main.basis) * worst)
        reason = "" if passed else f"lambda_min {min_eig:.3g} <= N * residual {len(main.basis) * worst:.3g}"
        return PostCheck(passed, worst, min_eig, len(main.basis), reason)


def _psd_part(matrix: np.ndarray) -> np.ndarray:
    """The nearest PSD matrix (eigenvalues clipped at 0)."""
    matrix = (matrix + matrix.T) / 2
    if matrix.size == 1:
        return np.maximum(matrix, 0.0)
    w, v = np.linalg.eigh(matrix)
    return (v * np.maximum(w, 0.0)) @ v.T

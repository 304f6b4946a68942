"""Sensor measurements and two continuous-discrete state estimators, batched over N runs.

The plant is the open-air PVTOL of `pvtol_design.model.numeric` (``open_air_rhs``: eqs 1-3
with viscous drag c and disturbances d_x, d_y, d_tau). A flight computer samples some
states every Ts seconds with additive Gaussian noise (`Measurements`) and holds its
commands (f, tau) over each period (zero-order hold). Two estimators reconstruct the
state from those samples:

- `KalmanFilter`: the steady-state discrete Kalman filter of the hover linearization
  (A, B of ``numeric.open_air_linearization``) discretized exactly at Ts;
- `ExtendedKalmanFilter`: the mean integrated through the nonlinear model (RK4), the
  covariance through the Jacobian at the estimate, the update in Joseph form.

Both model the disturbances (d_x, d_y, d_tau) as continuous white noise of power spectral
density W (3x3), entering through the columns 2..4 of B (G = B[:, 2:5]); the covariance
it adds over one period is computed exactly by Van Loan's method (`van_loan`).

Both share one batched interface (N runs in the columns of (6, N) arrays; (6,) for one
run), the one the simulation driver uses::

    state = est.start(xhat0)            # prior at the first sample
    xhat = est.correct(state, z)        # filtered estimate at this sample, (6, N)
    est.predict(state, u)               # prior at the next sample, (f, tau) held

`make_estimator_block` wraps an estimator as a discrete python-control block, and
`make_flight_computer` joins it to a controller (which then sees the estimates).
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Real
from typing import Sequence

import numpy as np

from pvtol_design.model import numeric
from pvtol_design.model.params import (
    DISTURBANCES,
    INPUTS,
    STATES,
    PVTOLParams,
    check_drag,
    check_finite,
    check_positive,
)

__all__ = [
    "DEFAULT_SAMPLE_TIME",
    "DEFAULT_SIGMA",
    "HAT_STATES",
    "EstimatorState",
    "ExtendedKalmanFilter",
    "KalmanFilter",
    "Measurements",
    "estimator_block_state",
    "discrete_controller",
    "make_estimator_block",
    "make_flight_computer",
    "check_covariance",
    "expm",
    "van_loan",
    "zoh",
]

#: Outputs of an estimator block: the estimated states.
HAT_STATES: tuple[str, ...] = tuple(f"{name}_hat" for name in STATES)
#: Columns of the open-air B (f, tau, d_x, d_y, d_tau) that the process noise enters by.
NOISE_COLUMNS = slice(2, 5)
#: Default standard deviation of every measurement, in the measured state's unit.
DEFAULT_SIGMA: float = 0.01
#: Default sample period [s] (50 Hz).
DEFAULT_SAMPLE_TIME: float = 0.02
#: Relative tolerance (of the largest entry) of the symmetry and semidefiniteness checks.
PSD_RTOL: float = 1e-10
#: Degree of the Taylor polynomial of `expm` (public: the compiled flights use the same).
TAYLOR_DEGREE = 18
_TAYLOR_DEGREE = TAYLOR_DEGREE
#: Default number of RK4 steps per sample period of the EKF's mean prediction.
DEFAULT_SUBSTEPS: int = 4

_N = len(STATES)
_TRIU = np.triu_indices(_N)


# --------------------------------------------------------------------------------------
# Checks
# --------------------------------------------------------------------------------------


def check_covariance(name: str, value, n: int, *, diagonal_ok: bool = False) -> np.ndarray:
    """An n x n symmetric positive semidefinite float matrix, checked.

    Parameters
    ----------
    name : str
        What the matrix is, for the messages.
    value : array_like
        The matrix (or, with `diagonal_ok`, its n diagonal entries).
    n : int
        Its size.
    diagonal_ok : bool, optional
        Accept a vector of n diagonal entries.

    Returns
    -------
    ndarray, shape (n, n)
        The symmetrized matrix (read-only).

    Raises
    ------
    TypeError
        Not numbers.
    ValueError
        Wrong shape, not finite, not symmetric or with an eigenvalue below
        ``-PSD_RTOL * max|entry|``.
    """
    if isinstance(value, (str, bytes, bool)) or isinstance(value, Real):
        raise TypeError(f"{name} must be a {n}x{n} matrix, got {value!r}")
    try:
        matrix = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a {n}x{n} matrix of numbers, got {value!r}") from None
    if diagonal_ok and matrix.shape == (n,):
        matrix = np.diag(matrix)
    if matrix.shape != (n, n):
        extra = f" (or {n} diagonal entries)" if diagonal_ok else ""
        raise ValueError(f"{name} must be {n}x{n}{extra}, got shape {matrix.shape}")
    if not np.all(np.isfinite(matrix)):
        raise ValueError(f"{name} must be finite")
    tol = PSD_RTOL * float(np.max(np.abs(matrix)))
    if np.any(np.abs(matrix - matrix.T) > tol):
        raise ValueError(f"{name} is not symmetric")
    matrix = (matrix + matrix.T) / 2
    smallest = float(np.min(np.linalg.eigvalsh(matrix)))
    if smallest < -tol:
        raise ValueError(f"{name} is not positive semidefinite (eigenvalue {smallest:.3g})")
    matrix.setflags(write=False)
    return matrix


def _check_params(params) -> PVTOLParams:
    if not isinstance(params, PVTOLParams):
        raise TypeError(f"params must be a PVTOLParams, got {type(params).__name__}")
    return params


def _psd_sqrt(matrix: np.ndarray) -> np.ndarray:
    """Symmetric square root S (S S = matrix) of a symmetric PSD matrix.

    Eigenvalues below ``n eps max(eigenvalue)`` (zero within rounding, or negative) count
    as 0, so that a singular R gives exactly no noise along its null space (the square root
    would turn a rounding error 1e-17 of a zero eigenvalue into a noise of 3e-9).
    """
    values, vectors = np.linalg.eigh(matrix)
    floor = len(values) * np.finfo(float).eps * max(float(np.max(values, initial=0.0)), 0.0)
    return (vectors * np.sqrt(np.where(values > floor, values, 0.0))) @ vectors.T


# --------------------------------------------------------------------------------------
# Measurements
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Measurements:
    """Which states a flight computer samples, how noisily and how often.

    Parameters
    ----------
    names : sequence of str, optional
        Measured states, a nonempty subset of `params.STATES` without repeats, in the
        order of the measurement vector z (default x, y, theta).
    covariance : array_like, optional
        R, the k x k covariance of the measurement noise v (symmetric positive
        semidefinite; a zero variance is an exact measurement). Default
        ``DEFAULT_SIGMA**2 * I``.
    sample_time : float, optional
        Ts [s] > 0 (default `DEFAULT_SAMPLE_TIME`).

    Notes
    -----
    z = C s + v with v ~ N(0, R) independent between samples (`sample`). Equality and the
    hash compare the names, R and Ts by value.

    Examples
    --------
    >>> m = Measurements.from_sigmas((0.1, 0.2), names=("x", "theta"), sample_time=0.05)
    >>> m.labels, m.C.shape, float(m.covariance[1, 1])
    (('x_m', 'theta_m'), (2, 6), 0.04000000000000001)
    """

    names: tuple[str, ...] = ("x", "y", "theta")
    covariance: np.ndarray | None = None
    sample_time: float = DEFAULT_SAMPLE_TIME

    def __post_init__(self) -> None:
        names = self.names
        if isinstance(names, (str, bytes)) or not isinstance(names, (Sequence, np.ndarray)):
            raise TypeError(f"measurements: names must be a sequence of state names, got {names!r}")
        names = tuple(names)
        if not names:
            raise ValueError("an estimator needs at least one measurement")
        for name in names:
            if not isinstance(name, str) or name not in STATES:
                raise ValueError(f"measurements: unknown state {name!r} (states: {', '.join(STATES)})")
        for name in names:
            if names.count(name) > 1:
                raise ValueError(f"measurements: state {name!r} listed twice")
        cov = self.covariance
        if cov is None:
            cov = DEFAULT_SIGMA**2 * np.eye(len(names))
        cov = check_covariance("measurement covariance", cov, len(names))
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "covariance", cov)
        object.__setattr__(self, "sample_time", check_positive("sample_time", self.sample_time))

    @classmethod
    def from_sigmas(
        cls, sigmas, names: Sequence[str] = ("x", "y", "theta"), sample_time: float = DEFAULT_SAMPLE_TIME
    ) -> "Measurements":
        """Independent measurement noises of standard deviations `sigmas`: R = diag(sigma^2).

        Raises
        ------
        ValueError
            A negative or non-finite sigma, or not one sigma per name.
        """
        if isinstance(sigmas, (str, bytes)) or not isinstance(sigmas, (Sequence, np.ndarray)):
            raise TypeError(f"measurements: sigmas must be a sequence of numbers, got {sigmas!r}")
        values = [check_finite(f"sigma[{i}]", s) for i, s in enumerate(sigmas)]
        if any(s < 0 for s in values):
            raise ValueError(f"measurement sigmas must be >= 0, got {values}")
        if isinstance(names, (Sequence, np.ndarray)) and not isinstance(names, (str, bytes)) and len(values) != len(names):
            raise ValueError(f"measurements: {len(values)} sigmas for {len(names)} measured states")
        return cls(names=names, covariance=np.diag(np.square(values)), sample_time=sample_time)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Measurements):
            return NotImplemented
        return (
            self.names == other.names
            and self.sample_time == other.sample_time
            and np.array_equal(self.covariance, other.covariance)
        )

    def __hash__(self) -> int:
        return hash((self.names, self.sample_time, self.covariance.tobytes()))

    @property
    def size(self) -> int:
        """k, the number of measured states."""
        return len(self.names)

    @property
    def C(self) -> np.ndarray:  # noqa: N802  (the textbook name)
        """The k x 6 output matrix: row i selects state ``names[i]``."""
        out = np.zeros((self.size, _N))
        out[np.arange(self.size), [STATES.index(name) for name in self.names]] = 1.0
        return out

    @property
    def noise_root(self) -> np.ndarray:
        """S, the symmetric square root of R that `sample` draws v = S n with (n standard normal)."""
        return _psd_sqrt(self.covariance)

    @property
    def labels(self) -> tuple[str, ...]:
        """Signal names of the measurements: ``<state>_m``."""
        return tuple(f"{name}_m" for name in self.names)

    def sample(self, state, rng: np.random.Generator) -> np.ndarray:
        """Noisy measurements z = C s + v of states `state`.

        Parameters
        ----------
        state : array_like, shape (6,) or (6, N)
            True states.
        rng : numpy.random.Generator
            Source of the noise v ~ N(0, R), drawn as S n with S the symmetric square root
            of R (eigenvalues clipped at 0, so a semidefinite R works) and n standard normal
            of shape (k, N).

        Returns
        -------
        ndarray, shape (k,) or (k, N)
        """
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        state, single = _as_columns("state", state, _N)
        noise = _psd_sqrt(self.covariance) @ rng.standard_normal((self.size, state.shape[1]))
        z = self.C @ state + noise
        return z[:, 0] if single else z


def _as_columns(name: str, value, rows: int, runs: int | None = None, finite: bool = True) -> tuple[np.ndarray, bool]:
    """`value` as a float (rows, N) array and whether it was given as one (rows,) vector.

    With `finite` False, NaN and infinite entries pass (a diverged run of a batch only
    spoils its own column).
    """
    array = np.array(value, dtype=float)
    single = array.ndim == 1
    if single:
        array = array[:, None]
    if array.ndim != 2 or array.shape[0] != rows or (runs is not None and array.shape[1] != runs):
        want = f"({rows}, {runs if runs is not None else 'N'})"
        raise ValueError(f"{name} must have shape ({rows},) or {want}, got {np.shape(value)}")
    if finite and not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite")
    return array, single


# --------------------------------------------------------------------------------------
# Discretization
# --------------------------------------------------------------------------------------


def expm(a) -> np.ndarray:
    """The matrix exponential of each matrix of a stack, numpy only.

    Parameters
    ----------
    a : array_like, shape (..., n, n)

    Returns
    -------
    ndarray, shape (..., n, n)

    Notes
    -----
    Scaling and squaring with a Taylor polynomial: X = A / 2^s with s the smallest
    integer making max ||X||_1 <= 1 over the stack, exp(X) ~ sum_{k<=18} X^k / k!
    (Horner), squared s times. The truncation error is <= e ||X||^19 / 19! < 2.3e-17
    relative, below the unit roundoff. A matrix with non-finite entries (a diverged run)
    gets a non-finite result without changing the scaling of the others. Same accuracy as ``scipy.linalg.expm`` (a test
    compares them) but only numpy's batched matmul: scipy's LAPACK calls run the small
    blocks of an EKF step through multithreaded OpenBLAS, which on a busy machine is
    hundreds of times slower.
    """
    a = np.asarray(a, dtype=float)
    norms = np.max(np.sum(np.abs(a), axis=-2), axis=-1, initial=0.0)
    norm = float(np.max(norms[np.isfinite(norms)], initial=0.0))  # a non-finite matrix gives NaNs only
    squarings = max(0, int(np.ceil(np.log2(norm)))) if norm > 1 else 0
    x = a / 2.0**squarings
    eye = np.eye(a.shape[-1])
    out = np.broadcast_to(eye, a.shape).copy()
    for k in range(_TAYLOR_DEGREE, 0, -1):
        out = eye + (x @ out) / k
    for _ in range(squarings):
        out = out @ out
    return out


def van_loan(a, qc, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Transition matrix and process covariance over one period, by Van Loan's method.

    Parameters
    ----------
    a : array_like, shape (n, n) or (N, n, n)
        Continuous-time A (or one per run).
    qc : array_like, shape (n, n)
        Continuous white-noise intensity G W G^T.
    ts : float
        Period [s].

    Returns
    -------
    phi : ndarray, shape of `a`
        exp(A ts).
    qd : ndarray, shape of `a`
        int_0^ts exp(A s) Qc exp(A^T s) ds (symmetrized).

    Notes
    -----
    exp([[-A, Qc], [0, A^T]] ts) = [[., F12], [0, F22]] gives phi = F22^T and
    qd = phi F12 (Van Loan 1978); `expm` takes the N blocks stacked.
    """
    a = np.asarray(a, dtype=float)
    n = a.shape[-1]
    big = np.zeros(a.shape[:-2] + (2 * n, 2 * n))
    big[..., :n, :n] = -a
    big[..., :n, n:] = qc
    big[..., n:, n:] = np.swapaxes(a, -1, -2)
    ex = expm(big * ts)
    phi = np.swapaxes(ex[..., n:, n:], -1, -2)
    qd = phi @ ex[..., :n, n:]
    return phi, (qd + np.swapaxes(qd, -1, -2)) / 2


def zoh(a, b, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretization (Ad, Bd) of x' = A x + B u with u held over each period ts.

    exp([[A, B], [0, 0]] ts) = [[Ad, Bd], [0, I]].
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n, m = b.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = a, b
    ex = expm(big * ts)
    return ex[:n, :n], ex[:n, n:]


# --------------------------------------------------------------------------------------
# The common interface
# --------------------------------------------------------------------------------------


@dataclass
class EstimatorState:
    """What an estimator carries between samples (mutated by `correct` and `predict`).

    Attributes
    ----------
    mean : ndarray, shape (6, N)
        The current estimate: the prior (predicted) one before `correct`, the filtered one
        after.
    covariance : ndarray, shape (6, 6) or (N, 6, 6)
        Its error covariance (for the `KalmanFilter` the covariance of its fixed gain's
        error, one matrix shared by the N runs unless P0 gave one per run).
    corrected : bool
        Whether `mean` is filtered with this sample's measurements already.
    single : bool
        Whether the run was started with a (6,) vector: results come back as vectors.
    """

    mean: np.ndarray
    covariance: np.ndarray
    corrected: bool = False
    single: bool = False

    @property
    def n_runs(self) -> int:
        """N, the number of runs."""
        return self.mean.shape[1]

    @property
    def estimate(self) -> np.ndarray:
        """`mean` as (6,) for a single run, else (6, N) (a copy)."""
        return self.mean[:, 0].copy() if self.single else self.mean.copy()


class _Estimator:
    """What both filters share: the model, the noises and the batched interface."""

    def __init__(self, params, drag, measurements, process_psd) -> None:
        self.params = _check_params(params)
        self.drag = check_drag(drag)
        if not isinstance(measurements, Measurements):
            raise TypeError(f"measurements must be a Measurements, got {type(measurements).__name__}")
        self.measurements = measurements
        self.process_psd = check_covariance("process noise PSD W", process_psd, len(DISTURBANCES), diagonal_ok=True)
        a, b = numeric.open_air_linearization(self.params, self.drag)
        self.A, self.B = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        noise = self.B[:, NOISE_COLUMNS]
        self.Qc = noise @ self.process_psd @ noise.T
        self.C = measurements.C
        self.R = np.array(measurements.covariance)
        self.u_hover = np.array([self.params.weight, 0.0])

    @property
    def sample_time(self) -> float:
        """Ts [s], the measurements' sample period."""
        return self.measurements.sample_time

    def _default_p0(self, runs: int) -> np.ndarray:
        raise NotImplementedError

    def _gain(self, state: EstimatorState) -> np.ndarray:
        raise NotImplementedError

    def _propagate(self, state: EstimatorState, u: np.ndarray) -> None:
        raise NotImplementedError

    def start(self, xhat0, P0=None) -> EstimatorState:  # noqa: N803
        """The prior at the first sample.

        Parameters
        ----------
        xhat0 : array_like, shape (6,) or (6, N)
            Prior estimate of the state at the first sample.
        P0 : array_like, shape (6, 6) or (N, 6, 6), optional
            Its error covariance (symmetric PSD); default: the steady-state prior
            covariance ``P_pred`` of the hover `KalmanFilter` with these measurements.

        Returns
        -------
        EstimatorState
        """
        mean, single = _as_columns("xhat0", xhat0, _N)
        runs = mean.shape[1]
        if P0 is None:
            cov = self._default_p0(runs)
        else:
            cov = np.array(P0, dtype=float)
            if cov.shape == (_N, _N):
                cov = check_covariance("P0", cov, _N).copy()
            elif cov.shape == (runs, _N, _N):
                cov = np.stack([check_covariance(f"P0[{i}]", c, _N) for i, c in enumerate(cov)])
            else:
                raise ValueError(f"P0 must have shape (6, 6) or ({runs}, 6, 6), got {cov.shape}")
            cov = self._shape_p0(cov, runs)
        return EstimatorState(mean=mean, covariance=cov, corrected=False, single=single)

    def _shape_p0(self, cov: np.ndarray, runs: int) -> np.ndarray:
        return cov

    def correct(self, state: EstimatorState, z) -> np.ndarray:
        """Filter the prior with this sample's measurements.

        Parameters
        ----------
        state : EstimatorState
            From `start` or `predict` (updated in place: mean and covariance).
        z : array_like, shape (k,) or (k, N)
            Measurements, in the order of ``measurements.names``. A run whose z or prior
            is not finite (a diverged run) gets a non-finite estimate; the other runs are
            unaffected (numpy may warn: run such batches under ``np.errstate``).

        Returns
        -------
        ndarray, shape (6, N) (or (6,) for a single run)
            The filtered estimate.

        Raises
        ------
        RuntimeError
            If this sample was corrected already (call `predict` first).
        """
        if state.corrected:
            raise RuntimeError("this sample is corrected already: call predict before the next correct")
        z, _ = _as_columns("z", z, self.measurements.size, state.n_runs, finite=False)
        gain = self._gain(state)
        innovation = z - self.C @ state.mean
        if gain.ndim == 2:
            state.mean = state.mean + gain @ innovation
        else:
            state.mean = state.mean + np.einsum("nik,kn->in", gain, innovation)
        factor = np.eye(_N) - gain @ self.C
        cov = factor @ state.covariance @ np.swapaxes(factor, -1, -2) + gain @ self.R @ np.swapaxes(gain, -1, -2)
        state.covariance = (cov + np.swapaxes(cov, -1, -2)) / 2
        state.corrected = True
        return state.estimate

    def predict(self, state: EstimatorState, u) -> EstimatorState:
        """Propagate the estimate to the next sample with (f, tau) held over the period.

        Parameters
        ----------
        state : EstimatorState
            Updated in place (normally corrected first; without a correction, e.g. a missed
            sample, the prior is propagated as it is).
        u : array_like, shape (2,) or (2, N)
            f [N] and tau [N m] held over the period.

        Returns
        -------
        EstimatorState
            `state`, now the prior at the next sample.
        """
        u, _ = _as_columns("u", u, len(INPUTS), state.n_runs, finite=False)
        self._propagate(state, u)
        state.corrected = False
        return state

    #: How many covariance entries an estimator block keeps in its state.
    covariance_entries: int = 0

    def _covariance_vector(self, cov: np.ndarray, runs: int) -> np.ndarray:
        """The entries of the covariance a block keeps in its state, (M, N)."""
        return np.zeros((0, runs))

    def _covariance_from_vector(self, entries: np.ndarray, runs: int) -> np.ndarray:
        return self._default_p0(runs)


# --------------------------------------------------------------------------------------
# The two filters
# --------------------------------------------------------------------------------------


class KalmanFilter(_Estimator):
    """Steady-state discrete Kalman filter of the hover linearization.

    Build it with `KalmanFilter.design` (or the constructor, same arguments).

    Attributes
    ----------
    Ad, Bd : ndarray, (6, 6) and (6, 2)
        exp(A Ts) and the ZOH input matrix of (f - m g, tau).
    C : ndarray, (k, 6)
        The measurements' output matrix.
    Qd : ndarray, (6, 6)
        Process covariance over one period (`van_loan`).
    R : ndarray, (k, k)
        Measurement covariance.
    L : ndarray, (6, k)
        python-control's `dlqe` gain: the *predictor* gain, xhat_pred[n+1] =
        Ad xhat_pred[n] + Bd v[n] + L (z[n] - C xhat_pred[n]).
    K : ndarray, (6, k)
        The filter (measurement-update) gain P_pred C^T (C P_pred C^T + R)^{-1}; L = Ad K.
    P_pred, P_filt : ndarray, (6, 6)
        Steady-state prior (a priori) and filtered (a posteriori) error covariances:
        P_filt = (I - K C) P_pred, P_pred = Ad P_filt Ad^T + Qd.
    poles : ndarray
        Eigenvalues of Ad - L C (the estimator's, discrete).

    Notes
    -----
    python-control 0.10.2's ``dlqe(A, G, C, QN, RN)`` solves the DARE
    P = A P A^T - A P C^T (C P C^T + RN)^{-1} C P A^T + G QN G^T (its P is the prior
    covariance) and returns L = A P C^T (C P C^T + RN)^{-1}, the gain of the one-step
    predictor; it is called here with G = I, QN = Qd. The gain is fixed: a P0 given to
    `start` only sets the error covariance the state reports (propagated exactly for that
    gain, it converges to P_pred / P_filt). The state is the full state, not a
    deviation: A has no x or y column (hover holds at any position), so only the input
    enters as the deviation (f - m g, tau).

    Examples
    --------
    >>> import numpy as np
    >>> from pvtol_design import KalmanFilter, Measurements, PVTOLParams
    >>> kf = KalmanFilter.design(PVTOLParams(), 0.0, Measurements(), [1e-4, 1e-4, 1e-6])
    >>> kf.L.shape, bool(np.all(np.abs(kf.poles) < 1))
    ((6, 3), True)
    >>> bool(np.allclose(kf.L, kf.Ad @ kf.K))                  # predictor gain = Ad times filter gain
    True
    """

    def __init__(self, params, drag, measurements, process_psd) -> None:
        import control as ct

        super().__init__(params, drag, measurements, process_psd)
        ts = self.sample_time
        self.Ad, self.Bd = zoh(self.A, self.B[:, : len(INPUTS)], ts)
        _, self.Qd = van_loan(self.A, self.Qc, ts)
        try:
            gain, p_pred, poles = ct.dlqe(self.Ad, np.eye(_N), self.C, self.Qd, self.R)
        except Exception as exc:  # python-control / scipy raise several kinds
            raise ValueError(
                f"no steady-state Kalman filter with measurements {', '.join(measurements.names)} "
                f"(a state they cannot see?): {' '.join(str(exc).split())}"
            ) from None
        self.L = np.asarray(gain, dtype=float)
        self.P_pred = np.asarray(p_pred, dtype=float)
        self.poles = np.asarray(poles).reshape(-1)
        if not (np.all(np.isfinite(self.L)) and np.all(np.abs(self.poles) < 1)):
            raise ValueError(
                f"no stable steady-state Kalman filter with measurements {', '.join(measurements.names)} "
                "(the model is not detectable from them)"
            )
        innovation_cov = self.C @ self.P_pred @ self.C.T + self.R
        self.K = np.linalg.solve(innovation_cov, self.C @ self.P_pred).T
        p_filt = (np.eye(_N) - self.K @ self.C) @ self.P_pred
        self.P_filt = (p_filt + p_filt.T) / 2

    @classmethod
    def design(cls, params: PVTOLParams, drag: float, measurements: Measurements, process_psd) -> "KalmanFilter":
        """Design the steady-state filter.

        Parameters
        ----------
        params : PVTOLParams
            The estimator's model.
        drag : float
            Viscous drag c >= 0 [N s/m].
        measurements : Measurements
            What is measured, R and Ts.
        process_psd : array_like
            W, the 3x3 PSD (or its 3 diagonal entries) of the white disturbances
            (d_x, d_y, d_tau).

        Raises
        ------
        ValueError
            Bad W or drag, or no stable filter (a state the measurements cannot see).
        """
        return cls(params, drag, measurements, process_psd)

    def _default_p0(self, runs: int) -> np.ndarray:
        return self.P_pred.copy()

    def _gain(self, state: EstimatorState) -> np.ndarray:
        return self.K

    def _propagate(self, state: EstimatorState, u: np.ndarray) -> None:
        state.mean = self.Ad @ state.mean + self.Bd @ (u - self.u_hover[:, None])
        cov = self.Ad @ state.covariance @ self.Ad.T + self.Qd
        state.covariance = (cov + np.swapaxes(cov, -1, -2)) / 2


class ExtendedKalmanFilter(_Estimator):
    """Continuous-discrete extended Kalman filter of the open-air model.

    Parameters
    ----------
    params : PVTOLParams
        The estimator's model.
    drag : float
        Viscous drag c >= 0.
    measurements : Measurements
        What is measured, R and Ts.
    process_psd : array_like
        W (3x3 or 3 diagonal entries) of the white disturbances (d_x, d_y, d_tau).
    substeps : int, optional
        RK4 steps per period for the mean (default `DEFAULT_SUBSTEPS`).

    Notes
    -----
    predict: the mean follows ``open_air_rhs`` with (f, tau) held and no disturbance
    (classical RK4, `substeps` steps, vectorized over N); the covariance
    P <- Phi P Phi^T + Qd with Phi, Qd from `van_loan` on the Jacobian at the filtered
    estimate and (f, tau) (one (N, 6, 6) stack). correct: K = P C^T (C P C^T + R)^{-1},
    P <- (I - K C) P (I - K C)^T + K R K^T (Joseph form). The default P0 of `start` is
    the hover `KalmanFilter`'s steady-state prior covariance P_pred (the filter is at its
    steady state if it starts at hover).

    Examples
    --------
    >>> from pvtol_design import ExtendedKalmanFilter, Measurements, PVTOLParams
    >>> ekf = ExtendedKalmanFilter(PVTOLParams(), 0.0, Measurements(), [1e-4, 1e-4, 1e-6])
    >>> ekf.sample_time, ekf.measurements.names
    (0.02, ('x', 'y', 'theta'))
    """

    def __init__(self, params, drag, measurements, process_psd, substeps: int = DEFAULT_SUBSTEPS) -> None:
        super().__init__(params, drag, measurements, process_psd)
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        self.substeps = int(substeps)
        self._p = np.asarray(numeric.open_air_param_vector(self.params, self.drag), dtype=float)
        self._rhs = numeric.open_air_rhs()
        self._hover_p = None

    def _default_p0(self, runs: int) -> np.ndarray:
        if self._hover_p is None:
            self._hover_p = KalmanFilter(self.params, self.drag, self.measurements, self.process_psd).P_pred
        return np.broadcast_to(self._hover_p, (runs, _N, _N)).copy()

    def _shape_p0(self, cov: np.ndarray, runs: int) -> np.ndarray:
        return np.broadcast_to(cov, (runs, _N, _N)).copy()

    def _gain(self, state: EstimatorState) -> np.ndarray:
        cov = state.covariance
        pct = cov @ self.C.T  # (N, 6, k)
        innovation_cov = self.C @ pct + self.R  # (N, k, k)
        return np.swapaxes(np.linalg.solve(innovation_cov, np.swapaxes(pct, -1, -2)), -1, -2)

    def _inputs(self, u: np.ndarray) -> np.ndarray:
        return np.concatenate([u, np.zeros((len(DISTURBANCES), u.shape[1]))])

    def _propagate(self, state: EstimatorState, u: np.ndarray) -> None:
        inputs = self._inputs(u)
        jac = np.asarray(numeric.open_air_jacobian(state.mean, inputs, self._p), dtype=float)
        jac = np.broadcast_to(jac, (state.n_runs, _N, _N))
        phi, qd = van_loan(jac, self.Qc, self.sample_time)
        cov = phi @ state.covariance @ np.swapaxes(phi, -1, -2) + qd
        state.covariance = (cov + np.swapaxes(cov, -1, -2)) / 2
        state.mean = self.integrate(state.mean, u)

    def integrate(self, x, u) -> np.ndarray:
        """The model's state one period later: RK4, `substeps` steps, (f, tau) = `u` held.

        Parameters
        ----------
        x : ndarray, shape (6, N)
        u : ndarray, shape (2, N)

        Returns
        -------
        ndarray, shape (6, N)
        """
        inputs, rhs, p = self._inputs(np.asarray(u, dtype=float)), self._rhs, self._p
        h = self.sample_time / self.substeps
        for _ in range(self.substeps):
            k1 = rhs(x, inputs, p)
            k2 = rhs(x + 0.5 * h * k1, inputs, p)
            k3 = rhs(x + 0.5 * h * k2, inputs, p)
            k4 = rhs(x + h * k3, inputs, p)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x

    covariance_entries = len(_TRIU[0])

    def _covariance_vector(self, cov: np.ndarray, runs: int) -> np.ndarray:
        return cov[:, _TRIU[0], _TRIU[1]].T

    def _covariance_from_vector(self, entries: np.ndarray, runs: int) -> np.ndarray:
        cov = np.zeros((runs, _N, _N))
        cov[:, _TRIU[0], _TRIU[1]] = entries.T
        cov[:, _TRIU[1], _TRIU[0]] = entries.T
        return cov


# --------------------------------------------------------------------------------------
# python-control blocks
# --------------------------------------------------------------------------------------


def _check_estimator(est) -> _Estimator:
    if not isinstance(est, _Estimator):
        raise TypeError(f"expected a KalmanFilter or an ExtendedKalmanFilter, got {type(est).__name__}")
    return est


def _pack(est: _Estimator, state: EstimatorState) -> np.ndarray:
    """An estimator block's state vector(s), (n,) or (n, N), from an `EstimatorState`."""
    out = np.concatenate([state.mean, est._covariance_vector(state.covariance, state.n_runs)])
    return out[:, 0] if state.single else out


def _unpack(est: _Estimator, vector) -> EstimatorState:
    """The prior `EstimatorState` held in an estimator block's state vector(s)."""
    vector, single = _as_columns("estimator block state", vector, _N + est.covariance_entries, finite=False)
    runs = vector.shape[1]
    cov = est._covariance_from_vector(vector[_N:], runs)
    return EstimatorState(mean=vector[:_N].copy(), covariance=cov, corrected=False, single=single)


def estimator_block_state(est, xhat0, P0=None) -> np.ndarray:  # noqa: N803
    """Initial state of `make_estimator_block`'s block: `est.start(xhat0, P0)` packed.

    Returns
    -------
    ndarray, shape (n,) or (n, N)
        The prior estimate (6), then for the EKF the 21 upper-triangular entries of P0
        (row by row).
    """
    est = _check_estimator(est)
    return _pack(est, est.start(xhat0, P0))


def make_estimator_block(est, name: str = "estimator"):
    """An estimator as a discrete-time python-control block (dt = Ts).

    Parameters
    ----------
    est : KalmanFilter or ExtendedKalmanFilter
    name : str, optional
        System name.

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``measurements.labels`` then ``f, tau``; outputs `HAT_STATES`; state the
        prior estimate at the current sample (``<state>_pred``), plus for the EKF the 21
        upper-triangular entries of its covariance (``P_<row>_<column>``); start it with
        `estimator_block_state`. The output is the corrected (filtered) estimate (it
        depends on z, not on f, tau); the update is ``predict(correct(state, z), (f, tau))``.
        ``block.pvtol_estimator`` is `est`.

    Notes
    -----
    The KF's block keeps no covariance: its gain is fixed. The functions accept states
    (n,) or (n, N) and inputs (k + 2,) or (k + 2, N).

    Examples
    --------
    >>> from pvtol_design import KalmanFilter, Measurements, PVTOLParams, make_estimator_block
    >>> kf = KalmanFilter.design(PVTOLParams(), 0.0, Measurements(), [1e-4, 1e-4, 1e-6])
    >>> block = make_estimator_block(kf)
    >>> block.input_labels, block.output_labels[:2], block.dt
    (['x_m', 'y_m', 'theta_m', 'f', 'tau'], ['x_hat', 'xdot_hat'], 0.02)
    """
    import control as ct

    est = _check_estimator(est)
    if not isinstance(name, str) or not name:
        raise TypeError(f"name must be a non-empty string, got {name!r}")
    k = est.measurements.size

    def updfcn(t, x, u, params):
        state = _unpack(est, x)
        u = np.asarray(u, dtype=float)
        est.correct(state, u[:k])
        est.predict(state, u[k:])
        return _pack(est, state)

    def outfcn(t, x, u, params):
        return est.correct(_unpack(est, x), np.asarray(u, dtype=float)[:k])

    states = [f"{s}_pred" for s in STATES]
    states += [f"P_{STATES[i]}_{STATES[j]}" for i, j in zip(*_TRIU, strict=False)][: est.covariance_entries]
    block = ct.nlsys(
        updfcn, outfcn, name=name, inputs=list(est.measurements.labels) + list(INPUTS),
        outputs=list(HAT_STATES), states=states, dt=est.sample_time, params={},
    )
    block.pvtol_estimator = est
    return block


def discrete_controller(controller, sample_time: float, *, name: str | None = None):
    """A controller block run at the samples of a flight computer, reading the estimates.

    Parameters
    ----------
    controller : control.NonlinearIOSystem
        Inputs include the six `params.STATES` (plus e.g. ``y_d``), outputs ``f, tau``
        (`algorithms.make_controller`, `lqr.make_lqr_controller`,
        `tracking.make_tracking_controller`).
    sample_time : float
        Ts [s].
    name : str, optional
        Default: the controller's name.

    Returns
    -------
    control.NonlinearIOSystem
        Discrete (dt = Ts), same outputs, params and states; each state input ``s``
        renamed ``s_hat``; the output function is the controller's.

    Notes
    -----
    A controller with states (e.g. tracking with ``integral=True``) is continuous-time;
    it is advanced by forward Euler at Ts: x_c[n+1] = x_c[n] + Ts f_c(t_n, x_c[n], u[n]),
    an O(Ts) approximation of its integral (for the tracking integrators, the error
    integral becomes a Riemann sum of the sampled errors).
    """
    import control as ct

    ts = check_positive("sample_time", sample_time)
    inputs = list(controller.input_labels)
    missing = [s for s in STATES if s not in inputs]
    if missing:
        raise ValueError(f"controller {controller.name} does not read the states {', '.join(missing)}")
    absent = [u for u in INPUTS if u not in controller.output_labels]
    if absent:
        raise ValueError(f"controller {controller.name} does not output {', '.join(absent)}")
    renamed = [f"{s}_hat" if s in STATES else s for s in inputs]
    outfcn, upd_fn = controller.outfcn, controller.updfcn
    updfcn = None
    if controller.nstates:

        def updfcn(t, x, u, params):
            x = np.asarray(x, dtype=float)
            return x + ts * np.asarray(upd_fn(t, x, u, params), dtype=float).reshape(x.shape)

    dims = {"states": list(controller.state_labels)} if controller.nstates else {}
    return ct.nlsys(
        updfcn, outfcn, name=controller.name if name is None else name, inputs=renamed,
        outputs=list(controller.output_labels), params=dict(controller.params), dt=ts, **dims,
    )


def make_flight_computer(controller, estimator_block, name: str = "flight_computer"):
    """The estimator and the controller as one discrete block: measurements in, (f, tau) out.

    Parameters
    ----------
    controller : control.NonlinearIOSystem
        A controller reading the six states (see `discrete_controller`).
    estimator_block : control.NonlinearIOSystem
        From `make_estimator_block`.
    name : str, optional
        System name.

    Returns
    -------
    control.InterconnectedSystem
        Discrete at Ts; inputs the measurement labels then the controller's other inputs
        (``y_d``, ...); outputs ``f, tau``; states the estimator block's then the
        controller's. Connected by signal names: the estimates ``<state>_hat`` feed the
        controller (a copy whose state inputs are renamed, `discrete_controller`: a
        controller with states is advanced by forward Euler at Ts), its f, tau feed the
        estimator's prediction. Its output at a sample is the controller evaluated on the
        corrected estimate. ``fc.pvtol_estimator`` is the estimator.

    Examples
    --------
    >>> from pvtol_design import (KalmanFilter, Measurements, PVTOLParams, make_controller,
    ...                           make_estimator_block, make_flight_computer)
    >>> kf = KalmanFilter.design(PVTOLParams(), 0.0, Measurements(), [1e-4, 1e-4, 1e-6])
    >>> fc = make_flight_computer(make_controller(1), make_estimator_block(kf))
    >>> fc.input_labels, fc.output_labels, fc.dt
    (['x_m', 'y_m', 'theta_m', 'y_d'], ['f', 'tau'], 0.02)
    """
    import control as ct

    est = getattr(estimator_block, "pvtol_estimator", None)
    if not isinstance(est, _Estimator):
        raise TypeError("estimator_block must come from make_estimator_block")
    ctrl = discrete_controller(controller, est.sample_time)
    others = [label for label in ctrl.input_labels if label not in HAT_STATES]
    clash = [label for label in others if label in estimator_block.input_labels]
    if clash:
        raise ValueError(f"controller input {clash[0]} clashes with an estimator input")
    inputs = list(est.measurements.labels) + others
    system = ct.interconnect(
        [estimator_block, ctrl], inplist=inputs, inputs=inputs, outlist=list(INPUTS),
        outputs=list(INPUTS), name=name,
    )
    system.pvtol_estimator = est
    return system

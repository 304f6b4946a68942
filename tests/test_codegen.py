"""Generated C code (`pvtol_design.outputs.codegen`) against the Python laws (issue 11, item 4).

Each controller's code is compiled with ``cc -std=c99 -Wall -Wextra -Werror -O2 -shared
-fPIC`` and called through ctypes.

Tolerance: each output of a law is a sum of at most about 30 floating-point operations
(products of gains and states, one sin/cos pair or a cos and a division, two saturations,
for F and gamma one sqrt or atan2 more). The C expressions are the Python ones with sums
and products reordered by sympy and common terms factored by cse, and libm's sin, cos,
atan2 differ from numpy's by under one unit in the last place. Each reordered or differently
rounded operation changes its result by at most u = 2^-53 = 1.1e-16 relative to the
magnitude of its operands, so the two results differ by at most about n u S with n <= 30
and S the largest intermediate magnitude, which on these states is below 30 times the
output's own scale (|value| plus m g for f and F, m g l for tau, 1 rad for gamma): a bound
of about 1e-13 relative. The test allows 1e-12 of |value| + scale, ten times that bound; a
wrong term, sign or constant would show up at 1e-3 relative or more. The closed loops are
compared to 1e-12 of the state's size for the same reason: the loops are stable over the
5 s of the check, so rounding differences of 1e-16 in the control do not grow to 1e-12.
"""

from __future__ import annotations

import ctypes
import json
import math
import shutil
import subprocess

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pvtol_design.cli import app as cli
from pvtol_design.cli import codegen as _codegen_cli  # noqa: F401  (registers the subcommand)
from pvtol_design.controllers.algorithms import CONTROLLER_INPUTS, controller_law, make_controller
from pvtol_design.model import numeric
from pvtol_design.model.blocks import Kernel, make_block
from pvtol_design.model.params import INPUTS, PVTOLParams
from pvtol_design.outputs import codegen

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-shared", "-fPIC"]
NO_CC = "no C compiler (cc, gcc or clang) on PATH: cannot compile the generated code"
needs_cc = pytest.mark.skipif(CC is None, reason=NO_CC)
CONTROLLERS = [1, 2, 3, "lqr"]
PHYSICAL = PVTOLParams(mass=2.0, gravity=9.81, inertia=0.5, arm_length=0.3)
TOLERANCE = 1e-12
N_STATES = 10_000


def _struct(name, fields):
    """A ctypes Structure of doubles, the layout of a generated C struct."""
    return type(name, (ctypes.Structure,), {"_fields_": [(field, ctypes.c_double) for field in fields]})


class Compiled:
    """A compiled controller: the generated code, its ctypes function and the Python law."""

    def __init__(self, controller, directory):
        self.code = codegen.generate_c(controller)
        prefix = self.code.prefix
        self.code.write(directory)
        shim = directory / f"{prefix}_defaults.c"  # exercises the generated default initializer
        shim.write_text(
            f'#include "{prefix}.h"\n'
            f"void {prefix}_defaults({prefix}_params *out)\n"
            f"{{ const {prefix}_params d = {prefix.upper()}_PARAMS_DEFAULT; *out = d; }}\n"
        )
        library = directory / f"lib{prefix}.so"
        done = subprocess.run([CC, *CFLAGS, "-o", str(library), str(directory / f"{prefix}.c"), str(shim), "-lm"],
                              capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        self.lib = ctypes.CDLL(str(library))
        self.Params = _struct("Params", self.code.param_names)
        self.Command = _struct("Command", ("f", "tau", "F", "gamma"))
        self.function = getattr(self.lib, self.code.function_name)
        self.function.argtypes = [ctypes.POINTER(ctypes.c_double), ctypes.c_double, ctypes.POINTER(self.Params),
                                  ctypes.POINTER(self.Command)]
        self.function.restype = None
        self.law, self.p = controller_law(controller)
        self.params = self.Params(*self.p)

    def defaults(self) -> tuple[float, ...]:
        out = self.Params()
        getattr(self.lib, f"{self.code.prefix}_defaults")(ctypes.byref(out))
        return tuple(getattr(out, n) for n in self.code.param_names)

    def __call__(self, state, y_d) -> tuple[float, float, float, float]:
        command = self.Command()
        self.function((ctypes.c_double * 6)(*state), float(y_d), ctypes.byref(self.params), ctypes.byref(command))
        return command.f, command.tau, command.F, command.gamma


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    if CC is None:
        pytest.skip(NO_CC)
    out = {}
    for key in CONTROLLERS:
        out[key] = Compiled(make_controller(key), tmp_path_factory.mktemp(f"c{key}"))
    out["physical-3"] = Compiled(make_controller(3, params=PHYSICAL, c=0.3, x_weight=0.2),
                                 tmp_path_factory.mktemp("physical"))
    return out


def _random_states(n: int) -> tuple[np.ndarray, np.ndarray]:
    """n seeded random states and set-points, plus the edge cases of 1 / cos theta (eqs 32, 42)."""
    rng = np.random.default_rng(20240611)
    low = np.array([-10, -3, -5, -3, -1.5, -3.0])
    states = rng.uniform(low, -low, size=(n, 6))
    y_d = rng.uniform(-5, 25, size=n)
    edge = np.zeros((6, 6))
    edge[:, 4] = [0.0, math.pi / 2, -math.pi / 2, math.pi, math.pi / 2 - 1e-13, 1.4]  # cos floored at 1e-12
    edge[:, 2] = 1.0
    return np.vstack([states, edge]), np.append(y_d, np.ones(6))


@needs_cc
@pytest.mark.parametrize("key", CONTROLLERS + ["physical-3"])
def test_compiled_law_matches_the_python_law_on_random_states(compiled, key):
    c = compiled[key]
    states, y_d = _random_states(N_STATES)
    f, tau = c.law(states.T, y_d, c.p)
    thrust, gimbal = numeric.thrust_map()(f, tau, c.p[3])  # eqs 4-6 with the nominal arm length
    ours = np.array([c(s, r) for s, r in zip(states, y_d, strict=False)])
    weight, arm = c.p[0] * c.p[1], c.p[3]
    for column, (python, scale) in enumerate(((f, weight), (tau, weight * arm), (thrust, weight), (gimbal, 1.0))):
        error = np.abs(ours[:, column] - python) / (np.abs(python) + scale)
        assert np.all(np.isfinite(ours[:, column]))
        assert error.max() <= TOLERANCE, (column, error.max())


@needs_cc
@pytest.mark.parametrize("key", CONTROLLERS + ["physical-3"])
def test_generated_default_initializer_holds_the_controller_values(compiled, key):
    c = compiled[key]
    assert c.defaults() == tuple(c.p) == c.code.param_values
    assert c.code.param_names[:4] == ("mass", "gravity", "inertia", "arm_length")


def _sampled_run(law, x0, y_d, params, *, period=0.01, steps=500):
    """The plant (eqs 1-3) with the control held over each sample period (zero-order hold)."""
    rhs, p = numeric.plant_rhs(), numeric.param_vector(params)
    state = np.array(x0, dtype=float)
    out = [state]
    for _ in range(steps):
        u = np.array(law(state, y_d)[:2])
        sol = solve_ivp(lambda t, z, u=u: rhs(z, u, p), (0.0, period), state, rtol=1e-10, atol=1e-12)
        state = sol.y[:, -1]
        out.append(state)
    return np.array(out)


@needs_cc
@pytest.mark.parametrize("key", CONTROLLERS)
def test_sampled_data_loop_with_the_c_law_follows_the_python_law(compiled, key):
    c = compiled[key]
    x0, y_d = (0.1, 0.2, 0.1, 0.2, 0.1, 0.12), 1.0  # the paper's Algorithm 1 scenario (sec 2.1.1)
    with_c = _sampled_run(c, x0, y_d, PVTOLParams())
    with_python = _sampled_run(lambda s, r: c.law(s, r, c.p), x0, y_d, PVTOLParams())
    assert np.all(np.isfinite(with_c))
    size = np.maximum(1.0, np.abs(with_python))
    assert np.max(np.abs(with_c - with_python) / size) <= TOLERANCE


# ---------------------------------------------------------------------------------------
# the generator itself


def test_generated_code_uses_only_math_h_and_no_memory_allocation():
    for key in CONTROLLERS:
        code = codegen.generate_c(make_controller(key))
        includes = [line for line in code.source.splitlines() + code.header.splitlines() if line.startswith("#include")]
        assert includes == ["#include <math.h>", f'#include "{code.prefix}.h"']
        for word in ("malloc", "calloc", "realloc", "free(", "static "):
            assert word not in code.source
        assert f"#define {code.prefix.upper()}_PARAMS_DEFAULT" in code.header


def test_trace_law_gives_the_papers_algorithm1_law_exactly():
    """u1 = k . z (eq 23), u2 = m(-y_kd ydot - y_kp (y - y_d)) + m g (eq 17), (f, tau) by eq 16."""
    law = codegen.trace_law(make_controller(1))
    x, xdot, y, ydot, theta, thetadot = law.states
    mass, gravity, _, arm, k1, k2, k3, k4, y_kp, y_kd = law.params
    u1 = k1 * theta + k2 * thetadot + k3 * x + k4 * xdot
    u2 = mass * (-y_kd * ydot - y_kp * (y - law.reference)) + mass * gravity
    import sympy as sp

    expected = (sp.sin(theta) * u1 + sp.cos(theta) * u2, arm * (-sp.cos(theta) * u1 + sp.sin(theta) * u2))
    assert all(sp.simplify(a - b) == 0 for a, b in zip(law.outputs, expected, strict=False))


def test_copysign_stand_in_evaluates_as_c_and_numpy_on_numbers():
    """|magnitude| with the sign of `sign` (math.copysign); on symbols unevaluated, and C's copysign in the code."""
    import sympy as sp

    for magnitude in (2.0, -2.0, 0.5, -3.25):
        for sign in (-0.5, 0.5, -7.0, 3.0):
            got = codegen.copysign(sp.Float(magnitude), sp.Float(sign))
            assert float(got) == math.copysign(magnitude, sign) == float(np.copysign(magnitude, sign))
    a, b = sp.symbols("a b", real=True)
    assert isinstance(codegen.copysign(a, b), codegen.copysign)
    assert "copysign(" in codegen.generate_c(make_controller(2)).source  # eq 32's guarded 1 / cos(theta)


def _law_without_the_reference(t, x, u, p):
    """f = m g - 2 ydot, tau = -l (th + thdot): a static law that ignores y_d (and x, xdot, y)."""
    return p[0] * p[1] - 2.0 * u[3], -p[3] * (u[4] + u[5])


@needs_cc
def test_a_law_that_ignores_y_d_compiles_warning_free_and_computes_its_values(tmp_path):
    """C99 with -Wall -Wextra -Werror: the unused y_d parameter must be voided; values as written."""
    names = ("ctrl_mass", "ctrl_gravity", "ctrl_inertia", "ctrl_arm_length")
    values = {"ctrl_mass": 2.0, "ctrl_gravity": 9.81, "ctrl_inertia": 0.5, "ctrl_arm_length": 0.3}
    block = make_block(Kernel(update=None, output=_law_without_the_reference, param_names=names), name="plain",
                       inputs=CONTROLLER_INPUTS, outputs=INPUTS, params=values)
    code = codegen.generate_c(block, prefix="plain")
    code.write(tmp_path)
    library = tmp_path / "libplain.so"
    done = subprocess.run([CC, *CFLAGS, "-o", str(library), str(tmp_path / "plain.c"), "-lm"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    function = ctypes.CDLL(str(library)).plain_control
    params, command = _struct("P", code.param_names)(2.0, 9.81, 0.5, 0.3), _struct("C", ("f", "tau", "F", "gamma"))()
    state = (0.3, -0.2, 1.1, 0.4, 0.05, -0.7)
    function((ctypes.c_double * 6)(*state), ctypes.c_double(5.0), ctypes.byref(params), ctypes.byref(command))
    f, tau = 2.0 * 9.81 - 2.0 * 0.4, -0.3 * (0.05 - 0.7)
    assert (command.f, command.tau) == pytest.approx((f, tau), rel=1e-15)
    assert (command.F, command.gamma) == pytest.approx((math.hypot(f, tau / 0.3), math.atan2(tau / 0.3, f)), rel=1e-15)


def _law_with_hypot(t, x, u, p):
    return np.hypot(u[0], u[1]), u[4]


def _law_that_branches(t, x, u, p):
    return (p[0] if u[4] > 0 else -p[0]), u[4]


def test_a_law_the_stand_in_cannot_trace_is_refused():
    import control as ct

    from pvtol_design.analysis.margins import hover_tracking_controller

    with pytest.raises(ValueError, match="static controllers"):
        codegen.generate_c(hover_tracking_controller())  # has states
    plain = ct.nlsys(None, lambda t, x, u, p: u[:2], inputs=7, outputs=2, name="plain")
    with pytest.raises(ValueError, match="static controllers"):
        codegen.generate_c(plain)  # no package kernel: its law is opaque
    with pytest.raises(AttributeError, match="numpy.einsum has no sympy counterpart"):
        _ = codegen.SYMPY_NUMPY.einsum
    for output, message in ((_law_with_hypot, "numpy.hypot has no sympy counterpart"),
                            (_law_that_branches, "cannot be traced")):
        block = make_block(Kernel(update=None, output=output, param_names=("ctrl_mass",)), name="odd",
                           inputs=CONTROLLER_INPUTS, outputs=INPUTS, params={"ctrl_mass": 1.0})
        with pytest.raises(ValueError, match=message):
            codegen.generate_c(block)
    with pytest.raises(ValueError, match="C identifier"):
        codegen.generate_c(make_controller(1), prefix="1abc")


# ---------------------------------------------------------------------------------------
# command line


def run(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_writes_the_two_files_of_generate_c(capsys, tmp_path):
    code, out, err = run(capsys, ["codegen", "--algorithm", "3", "--c", "0.05", "--mass", "2", "--out", str(tmp_path),
                                  "--prefix", "rocket", "--json"])
    assert code == 0 and err == ""
    data = json.loads(out)
    expected = codegen.generate_c(make_controller(3, c=0.05, params=PVTOLParams(mass=2.0)), prefix="rocket")
    assert (tmp_path / "rocket.h").read_text() == expected.header
    assert (tmp_path / "rocket.c").read_text() == expected.source
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rocket.c", "rocket.h"]  # no temporary file left
    assert data["function"] == "rocket_control" and data["params"]["c"] == 0.05 and data["params"]["mass"] == 2.0


def test_cli_text_output_names_the_files(capsys, tmp_path):
    code, out, err = run(capsys, ["codegen", "--algorithm", "1", "--poles", "-2,-2,-1,-1", "--out", str(tmp_path)])
    assert code == 0 and err == ""
    assert "pvtol_alg1_control" in out and str(tmp_path / "pvtol_alg1.c") in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--algorithm", "1", "--a", "0.2"], "--a does not apply to Algorithm 1"),
        (["--algorithm", "lqr", "--kp", "2"], "--kp does not apply to the LQR controller"),
        (["--algorithm", "3", "--mass", "-1"], "mass must be positive"),
        (["--algorithm", "2", "--b", "0"], "b must be positive"),
        (["--algorithm", "1", "--prefix", "my-code"], "C identifier"),
        (["--algorithm", "tracking"], "invalid choice"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_status_2(capsys, tmp_path, argv, message):
    code, out, err = run(capsys, ["codegen", *argv, "--out", str(tmp_path)])
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("pvtol-design: error: ") and message in err
    assert list(tmp_path.iterdir()) == []


def test_cli_output_directory_that_cannot_be_written_is_exit_status_2(capsys, tmp_path):
    missing = tmp_path / "missing"
    a_file = tmp_path / "file"
    a_file.write_text("")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        cases = [(missing, "does not exist"), (a_file, "not a directory")]
        import os

        if not os.access(locked, os.W_OK):  # root may write anywhere
            cases.append((locked, "not writable"))
        for path, message in cases:
            code, out, err = run(capsys, ["codegen", "--algorithm", "1", "--out", str(path)])
            assert code == 2 and out == "" and err.count("\n") == 1 and message in err
    finally:
        locked.chmod(0o700)
    assert list(locked.iterdir()) == []


def test_write_failure_leaves_no_partial_file(tmp_path, monkeypatch):
    code = codegen.generate_c(make_controller(2))
    (tmp_path / "pvtol_alg2.h").write_text("old header")
    import pvtol_design.outputs.files as files

    real_replace = files.os.replace

    def failing_replace(src, dst):
        if str(dst).endswith(".c"):
            raise OSError("disk full")
        return real_replace(src, dst)

    monkeypatch.setattr(files.os, "replace", failing_replace)
    with pytest.raises(OSError, match="disk full"):
        code.write(tmp_path)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["pvtol_alg2.h"]  # the header was replaced, the source never appeared, no temporary file
    assert (tmp_path / "pvtol_alg2.h").read_text() == code.header

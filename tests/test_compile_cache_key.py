"""The compile cache's key (`compile_cache.module_key`) changes exactly when the compiled code may (issue 17).

A loop module is loaded instead of compiled when its key matches, and numba's own cache
checks only the loop module file, so the key must cover everything numba bakes into the
machine code: the generated loop text, the source of every kernel it calls (the generated
model `pvtol_design.model.generated` among them), the modules it imports constants and
helpers from (`SUPPORT_MODULES`: the RK45 tableau of `integrate`, `blocks.stack_signals`),
the integrator template, and the package, numba, numpy and Python versions. Each is
changed here on its own (a copy of the file, or a monkeypatched version string), and the
key must change; with nothing changed it must not.
"""

from __future__ import annotations

import importlib
import inspect
import shutil
import sys
import textwrap
from pathlib import Path

import pytest

numba = pytest.importorskip("numba")
import numpy  # noqa: E402

import pvtol_design  # noqa: E402
from pvtol_design.controllers.algorithms import make_controller  # noqa: E402
from pvtol_design.model import blocks, generated  # noqa: E402
from pvtol_design.model.plant import make_plant  # noqa: E402
from pvtol_design.simulation import compile_cache, fast, integrate  # noqa: E402
from pvtol_design.simulation.closed_loop import closed_loop  # noqa: E402


@pytest.fixture(scope="module")
def real_loop():
    """Algorithm 1's fused loop: its generated source and kernels, as `compile_cache.load` gets them."""
    loop = fast.fuse(closed_loop(make_plant(), make_controller(1)))
    return loop.source, loop.kernels, loop.stops()


def _key(real_loop):
    source, kernels, stops = real_loop
    return compile_cache.module_key(compile_cache.module_source(source, kernels, stops), kernels)


def test_nothing_changed_gives_the_same_key(real_loop):
    first = _key(real_loop)
    assert _key(real_loop) == first
    source, kernels, stops = real_loop
    again = fast.fuse(closed_loop(make_plant(), make_controller(1)))
    assert _key((again.source, again.kernels, again.stops())) == first  # a rebuilt loop
    assert len(first) == 24 and int(first, 16) >= 0


def test_the_key_covers_the_files_numba_compiles_in(real_loop):
    _, kernels, _ = real_loop
    files = set(compile_cache.dependency_files(kernels))
    expected = {compile_cache.TEMPLATE, Path(inspect.getsourcefile(integrate)), Path(inspect.getsourcefile(blocks)),
                Path(inspect.getsourcefile(generated))}
    expected |= {Path(inspect.getsourcefile(f)) for f in kernels.values()}
    assert files == expected
    assert Path(inspect.getsourcefile(generated)) in files  # the generated model (plant_rhs)


@pytest.mark.parametrize(
    ("target", "attribute"),
    [(numba, "__version__"), (numpy, "__version__"), (sys, "version"), (pvtol_design, "__version__")],
    ids=["numba", "numpy", "python", "pvtol_design"],
)
def test_a_version_change_changes_the_key(real_loop, monkeypatch, target, attribute):
    before = _key(real_loop)
    monkeypatch.setattr(target, attribute, getattr(target, attribute) + ".1")
    assert _key(real_loop) != before
    monkeypatch.undo()
    assert _key(real_loop) == before


def test_a_change_of_the_generated_loop_text_changes_the_key(real_loop):
    source, kernels, stops = real_loop
    before = _key(real_loop)
    assert _key((source.replace("y0 = x[0]", "y0 = x[0] + 0.0", 1), kernels, stops)) != before
    assert _key(("    \n" + source, kernels, stops)) != before  # even a blank line: the loop file differs
    tumble = compile_cache.Stop(4, 1.5, integrate.DIVERGED, inclusive=False)  # a sweep's tumbling bound
    with_stop = _key((source, kernels, (tumble,)))
    assert with_stop != before
    for other in (compile_cache.Stop(4, 0.75, integrate.DIVERGED, inclusive=False),
                  compile_cache.Stop(2, 1.5, integrate.DIVERGED, inclusive=False),
                  compile_cache.Stop(4, 1.5, integrate.DIVERGED, inclusive=True),
                  compile_cache.Stop(4, 1.5, integrate.SINGULAR, inclusive=False)):
        assert _key((source, kernels, (other,))) not in (before, with_stop)


def _copy_and_edit(monkeypatch, tmp_path, module, edit):
    """Point `module`'s source file lookups at an edited copy (the installed file stays as it is)."""
    original = Path(inspect.getsourcefile(module))
    copy = tmp_path / original.name
    shutil.copyfile(original, copy)
    real = inspect.getsourcefile

    def lookup(obj):
        found = real(obj)
        return str(copy) if found and Path(found) == original else found

    monkeypatch.setattr(compile_cache.inspect, "getsourcefile", lookup)
    copy.write_text(edit(copy.read_text()))


@pytest.mark.parametrize("which", ["generated-model", "integrate-tableau", "blocks-helpers", "controller-kernel"])
def test_a_change_of_any_source_file_the_code_depends_on_changes_the_key(real_loop, monkeypatch, tmp_path, which):
    before = _key(real_loop)
    _, kernels, _ = real_loop
    module = {"generated-model": generated, "integrate-tableau": integrate, "blocks-helpers": blocks}.get(which)
    if module is None:  # the controller's kernel file (Algorithm 1's law)
        module = sys.modules[next(f for f in kernels.values() if "algorithm1" in f.__name__).__module__]
    _copy_and_edit(monkeypatch, tmp_path, module, lambda text: text + "\n# edited\n")
    assert _key(real_loop) != before
    monkeypatch.undo()
    assert _key(real_loop) == before


def test_a_change_of_the_integrator_template_changes_the_key(real_loop, monkeypatch, tmp_path):
    before = _key(real_loop)
    copy = tmp_path / "rk45_template.py"
    copy.write_text(compile_cache.TEMPLATE.read_text().replace("SAFETY", "(SAFETY * 1.0)", 1))
    monkeypatch.setattr(compile_cache, "TEMPLATE", copy)
    assert _key(real_loop) != before


def test_a_kernel_file_edited_in_place_changes_the_key(monkeypatch, tmp_path):
    """A kernel module of one's own: its file rewritten (as an editor would) changes the key."""
    path = tmp_path / "h2_kernel_module.py"
    path.write_text(textwrap.dedent('''
        def kernel(t, x, u, p):
            return x[0] * 2.0
    '''))
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module("h2_kernel_module")
    kernels = {"K0_out": module.kernel}
    before = compile_cache.module_key("text", kernels)
    assert compile_cache.module_key("text", kernels) == before
    path.write_text(path.read_text().replace("2.0", "3.0"))
    assert compile_cache.module_key("text", kernels) != before
    assert compile_cache.module_key("other text", kernels) != compile_cache.module_key("text", kernels)
    sys.modules.pop("h2_kernel_module", None)


@pytest.mark.parametrize("inclusive", [True, False])
def test_a_stop_condition_source_stops_at_its_limit_as_documented(inclusive):
    """Stop.source(): |y[index]| >= limit (inclusive) or > limit ends a run with `code`; run as plain Python."""
    stop = compile_cache.Stop(index=2, limit=1.25, code=integrate.DIVERGED, inclusive=inclusive)
    namespace = {}
    exec("def check(y):\n" + stop.source() + "    return 0\n", namespace)  # noqa: S102 - the text under test
    check = namespace["check"]
    for value, expected in ((1.0, 0), (-1.2499999, 0), (1.25, integrate.DIVERGED if inclusive else 0),
                            (-1.25, integrate.DIVERGED if inclusive else 0), (1.2500001, integrate.DIVERGED),
                            (-7.0, integrate.DIVERGED)):
        y = [0.0, 9.0, value, 9.0]
        assert check(y) == expected, (value, inclusive)

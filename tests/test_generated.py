"""The checked-in numeric model is what sympy derives now (issue 9 item 1: a freshness test).

`pvtol_design.model.generated` is printed from `pvtol_design.model.symbolic` (eqs 1-6, 19-25)
and `pvtol_design.model.flat` by `pvtol_design.model.generate`; if the derivation changes and
the file is not regenerated, this fails. The run-time path never imports sympy (checked in
tests/test_imports.py); these tests do, on purpose.
"""

import numpy as np

from pvtol_design.model import generate, generated


def test_regenerating_the_numeric_model_reproduces_the_checked_in_file_exactly():
    assert generate.generated_source() == generate.generated_path().read_text()


def test_generate_check_reports_a_stale_file(tmp_path, monkeypatch, capsys):
    stale = tmp_path / "generated.py"
    stale.write_text(generate.generated_path().read_text().replace("numpy.sin", "numpy.cos", 1))
    monkeypatch.setattr(generate, "generated_path", lambda: stale)
    assert generate.main(["--check"]) == 1
    assert "stale" in capsys.readouterr().out
    assert generate.main([]) == 0 and generate.main(["--check"]) == 0


def test_generated_plant_equals_the_symbolic_model_at_random_points():
    """The printed right-hand side evaluates like the sympy expressions (eqs 1-3)."""
    import sympy as sp

    from pvtol_design.model import symbolic

    model = symbolic.derive_model()
    rng = np.random.default_rng(3)
    for _ in range(20):
        state, inputs = rng.normal(size=6), rng.normal(size=2)
        p = rng.uniform(0.2, 5.0, size=4)
        subs = dict(zip(model.states + model.inputs + model.params, [*state, *inputs, *p], strict=False))
        expected = np.array([float(sp.N(e.subs(subs), 30)) for e in model.rhs])
        got = np.array(generated.plant_rhs(0.0, state, inputs, p), dtype=float)
        np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-13)

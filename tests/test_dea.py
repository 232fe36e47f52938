"""The DEA toolbox: relative-degree histories, pivots, generated code and bad input."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import sympy as sp

from offboard.control.model import slung_load
from offboard.control.systems import get_system, spacecraft
from offboard.dea.algorithm import DEAError, dynamic_extension
from offboard.dea.codegen import generate_law, law_expressions

EXPECTED = {
    # name: (relative-degree history, pivots, full-state linearizable)
    "sls": ([[2, 2, 2, 2], [3, 3, 3, 2], [4, 4, 4, 2], [5, 5, 5, 2], [6, 6, 6, 2]],
            [(3, 1)] * 4, True),
    "isidori": ([[1, 1], [2, 2]], [(1, 1)], False),
    "spacecraft": ([[2, 2], [3, 3], [4, 4]], [(1, 2), (1, 2)], True),
    "pendulum": ([[2, 2, 2], [3, 3, 3], [4, 4, 4]], [(3, 3), (3, 3)], True),
    "quadrotor": ([[2, 2, 2, 2], [3, 3, 3, 2], [4, 4, 4, 2]], [(3, 1), (3, 1)], True),
}


@pytest.fixture(scope="module")
def results():
    out = {}
    for name in EXPECTED:
        s = get_system(name)
        out[name] = (s, dynamic_extension(s.f, s.g, s.h, s.x, s.x0))
    return out


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_relative_degree_history(results, name):
    system, result = results[name]
    history, pivots, full = EXPECTED[name]
    assert result.relative_degrees == history
    assert result.pivots == pivots
    assert result.steps == len(pivots)
    assert result.converged
    assert result.full_state_linearizable is full
    assert len(result.x) == len(system.x) + result.steps
    assert result.history[-1].rank == result.m


def test_sls_matches_thesis(results):
    system, result = results["sls"]
    assert [step.rank for step in result.history] == [2, 2, 2, 2, 4]
    assert sum(result.relative_degree) == 20 == len(system.x) + 4
    # Steps 1-3: the first three rows of A are [t_beta / c_alpha, -t_alpha, 1] in column 1 only.
    a1 = result.history[1].decoupling
    vals = [float(sp.sympify(a1[i, 0]).subs({"beta": 0.3, "alpha": -0.2})) for i in range(3)]
    assert vals == pytest.approx([np.tan(0.3) / np.cos(-0.2), -np.tan(-0.2), 1.0], rel=1e-12)
    assert all(a1[i, j] == 0 for i in range(3) for j in range(1, 4))


def test_spacecraft_origin_is_reported_singular():
    s = spacecraft(spin=0.0)
    with pytest.raises(DEAError, match="singular point") as info:
        dynamic_extension(s.f, s.g, s.h, s.x, s.x0)
    assert info.value.result is not None
    assert info.value.result.relative_degrees == [[2, 2], [3, 3], [4, 4]]


def test_step_limit_is_reported():
    s = get_system("sls")
    with pytest.raises(DEAError, match="step limit"):
        dynamic_extension(s.f, s.g, s.h, s.x, s.x0, max_steps=2)


def test_user_k_and_s_per_step():
    s = get_system("isidori")
    x3 = s.x[2]
    result = dynamic_extension(s.f, s.g, s.h, s.x, s.x0, k={1: 0}, s={1: 1 + x3 ** 2})
    assert result.relative_degrees == [[1, 1], [2, 2]]
    # u1 = k + s xi1 = (1 + x3^2) xi1 enters the drift of x1.
    assert sp.simplify(result.f[0] - (1 + x3 ** 2) * result.xi[0]) == 0


def _random_states(result, rng, count):
    """Admissible random extended states (angles away from the +-90 deg singularities)."""
    n = len(result.x)
    return [result.x0 + rng.uniform(-0.4, 0.4, n) for _ in range(count)]


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n == "sls" else n
                                  for n in sorted(EXPECTED)])  # sympy's sls law: 15 s
def test_generated_law_equals_sympy(results, name):
    _, result = results[name]
    law = generate_law(result, cache=False)
    inputs, outputs, layout = law_expressions(result)
    reference = sp.lambdify([sp.sympify(v) for v in inputs], [sp.sympify(e) for e in outputs],
                            modules="numpy", cse=True)
    rng = np.random.default_rng(7)
    worst = 0.0
    for x in _random_states(result, rng, 100):
        v_r = rng.normal(size=result.m)
        got = law.into(x, v_r, np.empty(layout.size))
        want = np.asarray(reference(*x, *v_r), dtype=float)
        assert np.all(np.isfinite(got))
        worst = max(worst, float(np.max(np.abs(got - want) / np.maximum(1.0, np.abs(want)))))
    assert worst <= 1e-9


def test_python_backend_equals_llvm(results):
    _, result = results["sls"]
    fast = generate_law(result, backend="llvm", cache=False)
    slow = generate_law(result, backend="python", cache=False)
    rng = np.random.default_rng(3)
    for x in _random_states(result, rng, 20):
        v_r = rng.normal(size=4)
        a = fast.into(x, v_r, np.empty(fast.layout.size))
        b = slow.into(x, v_r, np.empty(slow.layout.size))
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)


def test_tracking_step_monitors_are_the_expressions(results):
    """Monitors of the state come out of a compiled tracking step as their own values (here
    on the quadrotor, which no law of the product uses), after the usual outputs; an
    expression of anything but the state is refused."""
    from offboard.dea.codegen import generate_tracking_step

    system, result = results["quadrotor"]
    phi, theta = system.x[3:5]
    watched = (sp.cos(phi) * sp.cos(theta), system.x[0] ** 2 - sp.sin(theta))
    step = generate_tracking_step(result, (True, True, True, False), watched, cache=False)
    if step is None:
        pytest.skip("symengine has no LLVM backend here")
    layout = step.layout
    assert layout.n_monitor == 2 and layout.outputs["monitor"].stop == layout.n_out
    rng = np.random.default_rng(11)
    reference = sp.lambdify(system.x, watched, modules="numpy")
    for x in _random_states(result, rng, 20):
        inp = np.zeros(layout.inputs["h"].stop)
        inp[layout.inputs["xbar"]] = x
        out = step.raw(inp, np.empty(layout.n_out))
        np.testing.assert_allclose(out[layout.outputs["monitor"]],
                                   reference(*x[:result.n]), rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="not only on the system's state"):
        generate_tracking_step(result, (True, True, True, False), (sp.Symbol("k"),),
                               cache=False)


def _gradient(fun, x, eps=1e-5):
    g = np.empty((fun(x).size, x.size))
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = eps
        g[:, i] = (fun(x + e) - fun(x - e)) / (2 * eps)
    return g


def test_sls_linearization_holds(results):
    """Along the true extended dynamics (model xdot with the generated u, and xi_dot),
    d/dt L_f^k h = L_f^(k+1) h below the relative degree and y^(r) = v_r at it."""
    _, result = results["sls"]
    law = generate_law(result, cache=False)
    model = slung_load()
    r = law.layout.relative_degree
    starts = np.cumsum([0, *r[:-1]])
    rng = np.random.default_rng(11)
    for x in _random_states(result, rng, 30):
        v_r = rng.normal(size=4)
        out = law.evaluate(x, v_r)
        xdot = np.concatenate([model.xdot(x[:16], out.u), out.xi_dot])
        grad = _gradient(lambda z, v=v_r: law.evaluate(z, v).lie, x)
        ddt = grad @ xdot
        for i in range(4):
            chain = out.lie[starts[i]:starts[i] + r[i]]
            expected = np.append(chain[1:], v_r[i])
            np.testing.assert_allclose(ddt[starts[i]:starts[i] + r[i]], expected,
                                       rtol=1e-5, atol=1e-5)


def test_cache_round_trip(results, tmp_path, monkeypatch):
    monkeypatch.setenv("SLS_CACHE_DIR", str(tmp_path))
    _, result = results["quadrotor"]
    first = generate_law(result)
    assert first.path is not None and (tmp_path / first.path.split("/")[-1]).exists()
    second = generate_law(result)
    x = result.x0 + 0.1
    np.testing.assert_array_equal(first.evaluate(x, [1, 2, 3, 4]).vbar,
                                  second.evaluate(x, [1, 2, 3, 4]).vbar)


# --- bad input --------------------------------------------------------------------------------

def _isidori():
    s = get_system("isidori")
    return s.f, s.g, s.h, s.x, s.x0


def test_non_square_system_is_rejected():
    f, g, h, x, x0 = _isidori()
    with pytest.raises(ValueError, match="non-square"):
        dynamic_extension(f, g, sp.Matrix([x[0]]), x, x0)


def test_shape_mismatch_is_rejected():
    f, g, h, x, x0 = _isidori()
    with pytest.raises(ValueError, match="f must be 4x1"):
        dynamic_extension(f[:3, :], g, h, x, x0)
    with pytest.raises(ValueError, match="g must have 4 rows"):
        dynamic_extension(f, g[:3, :], h, x, x0)


def test_x0_missing_symbol_is_rejected():
    f, g, h, x, x0 = _isidori()
    partial = {k: v for k, v in x0.items() if str(k) != "x3"}
    with pytest.raises(ValueError, match="missing a value for x3"):
        dynamic_extension(f, g, h, x, partial)


def test_nan_in_x0_is_rejected():
    f, g, h, x, x0 = _isidori()
    with pytest.raises(ValueError, match="not finite for x2"):
        dynamic_extension(f, g, h, x, [0.0, float("nan"), 0.0, 0.0])


def test_free_parameter_is_rejected():
    f, g, h, x, x0 = _isidori()
    with pytest.raises(ValueError, match="not states: k"):
        dynamic_extension(f * sp.Symbol("k"), g, h, x, x0)


def _sls(*args):
    return subprocess.run([sys.executable, "-m", "offboard", *args], capture_output=True,
                          text=True, timeout=120)


def test_cli_bad_system_is_one_line():
    proc = _sls("derive", "--system", "nope")
    assert proc.returncode != 0
    assert len(proc.stderr.strip().splitlines()) == 1 and "nope" in proc.stderr


def test_cli_bad_airframe_is_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\nmass = -1.0\n")
    proc = _sls("derive", "--airframe", str(bad))
    assert proc.returncode != 0
    assert proc.stderr.strip().splitlines() == [
        "sls derive: error: vehicle.mass: must be > 0, got -1.0"]


def test_cli_prints_steps():
    proc = _sls("derive", "--system", "quadrotor")
    assert proc.returncode == 0, proc.stderr
    assert "Step 2: added controller state xi2" in proc.stdout
    assert "pivot (i0, j0) = (3, 1)" in proc.stdout
    assert "r = [4, 4, 4, 2]" in proc.stdout
    assert "Generated law:" in proc.stdout


def test_cli_derives_a_users_own_system(tmp_path):
    """A system the toolbox does not ship (planar VTOL), given as FILE.py:FUNCTION."""
    (tmp_path / "pvtol.py").write_text(
        "import sympy as sp\n"
        "from offboard.control.systems import System\n\n"
        "def pvtol():\n"
        "    y, z, th, vy, vz, w = sp.symbols('y z theta v_y v_z omega', real=True)\n"
        "    x = [y, z, th, vy, vz, w]\n"
        "    f = sp.Matrix([vy, vz, w, 0, -9.81, 0])\n"
        "    g = sp.Matrix([[0, 0], [0, 0], [0, 0], [-sp.sin(th), 0], [sp.cos(th), 0], [0, 1]])\n"
        "    return System('pvtol', 'planar VTOL', f, g, sp.Matrix([y, z]), x,\n"
        "                  dict.fromkeys(x, 0.0))\n")
    proc = _sls("derive", "--system", f"{tmp_path / 'pvtol.py'}:pvtol")
    assert proc.returncode == 0, proc.stderr
    assert "r = [4, 4], total relative degree 8 = extended state dimension 8" in proc.stdout
    assert "pivot (i0, j0) = (2, 1)" in proc.stdout
    missing = _sls("derive", "--system", f"{tmp_path / 'pvtol.py'}:nope")
    assert missing.returncode != 0 and len(missing.stderr.strip().splitlines()) == 1

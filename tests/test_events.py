"""The event root finder (regula falsi (Anderson-Bjorck) on the step's bracket, then a secant
step) and the background runner the calibration compiles beside."""

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

import granjax as gj
from granjax._runtime._background import Background
from granjax.driver._events import EventRegulaFalsi


def _solve(fn, a, lower, upper, tol=1e-12):
    return optx.root_find(lambda t, args: fn(t, args), EventRegulaFalsi(rtol=tol, atol=tol), jnp.asarray(upper),
                          args=a, options={"lower": lower, "upper": upper}, throw=False)


def _root(fn, a, lower, upper, tol=1e-12):
    sol = _solve(fn, a, lower, upper, tol)
    return sol.value, sol.result


@pytest.mark.parametrize("lower, upper", [(0.5, 3.0), (1.9, 2.2)])
def test_the_root_finder_finds_a_root_and_its_derivative(lower, upper):
    # the tuple diffrax passes: the triggered event's value, zeros for the others
    def f(t, a):
        return (jnp.zeros(()), t ** 2 - a, jnp.zeros(())), None

    a = 4.0
    t, result = _root(f, a, lower, upper)
    assert result == optx.RESULTS.successful
    assert abs(float(t) - 2.0) < 1e-12
    # the root's derivative, implicitly: d sqrt(a)/da = 1 / (2 sqrt(a))
    g = jax.grad(lambda a_: _root(f, a_, lower, upper)[0])(a)
    assert abs(float(g) - 0.25) < 1e-12


def test_the_root_of_a_decreasing_function_and_of_no_event():
    t, _ = _root(lambda t, a: ((a - t,), None), 1.25, 0.0, 2.0)  # decreasing through its root
    assert abs(float(t) - 1.25) < 1e-12
    # no event triggered: diffrax passes the distance to the step's end, root at its end
    t, _ = _root(lambda t, a: ((a - t, a - t), None), 2.0, 0.0, 2.0)
    assert float(t) == pytest.approx(2.0, abs=1e-12)


def test_the_root_finder_takes_a_few_evaluations_not_a_bisections_forty():
    # each step is one evaluation of the dense output and every event function (the
    # bifurcation's zone solve among them): bisection to 1e-12 from a unit bracket took 40
    def steps(fn, a, lower, upper):
        sol = _solve(fn, a, lower, upper)
        assert sol.result == optx.RESULTS.successful
        return int(sol.stats["num_steps"]), float(sol.value)

    # a boolean event or the time limit: a line, found by the first secant step
    n, t = steps(lambda t, a: ((jnp.zeros(()), a - t), None), 2.0, 0.0, 2.0)
    assert n <= 2 and t == 2.0
    n, t = steps(lambda t, a: ((t - a,), None), 0.3, 0.0, 1.0)
    assert n <= 3 and abs(t - 0.3) < 1e-15
    # smooth and strongly curved over the bracket (regula falsi alone keeps one end for
    # dozens of steps; Anderson-Bjorck scales the kept end's value): 10 and 15 steps
    for fn, a, root, most in ((lambda t, a: ((jnp.exp(8.0 * t) - a,), None), 2.0, np.log(2.0) / 8.0, 12),
                              (lambda t, a: ((t ** 3 - a,), None), 0.2, 0.2 ** (1 / 3), 16)):
        n, t = steps(fn, a, 0.0, 1.0)
        assert n <= most and abs(t - root) < 1e-12, (n, t, root)
    # ends of one sign (no root in the bracket): bisects towards the upper end, as diffrax
    # expects of a step that triggered nothing
    n, t = steps(lambda t, a: ((t + a,), None), 1.0, 0.0, 1.0)
    assert abs(t - 1.0) < 1e-11


def test_the_event_time_is_smooth_in_the_inputs():
    # central differences of the root see a smooth function (the secant step), not the
    # grid of a bracketing method's ends, of width ~tol
    def f(t, a):
        return ((jnp.exp(t) - a,), None)

    h = 1e-6
    a = 3.0
    fd = (float(_root(f, a + h, 0.0, 2.0)[0]) - float(_root(f, a - h, 0.0, 2.0)[0])) / (2 * h)
    assert abs(fd - 1.0 / a) < 1e-7


def test_a_stop_condition_is_met_at_the_end_of_its_stage():
    law = gj.EvesqueIsotropic()
    for stage, quantity, value in ((gj.drained_triaxial(1.0, "q >= 150", control="stress"), "q", 150.0),
                                   (gj.drained_triaxial(1e-3, "eps1 >= 0.05"), "eps1", 0.05),
                                   (gj.undrained(1e-3, "eps1 >= 0.02"), "eps1", 0.02)):
        prog = gj.program(stage)
        tr = gj.check(gj.simulate(law, law.default_params(), prog, gj.initial_state(p=100.0, e=0.75)), prog)
        assert abs(tr.final(quantity) - value) <= 1e-9 * value, (quantity, tr.final(quantity))


def test_background_returns_the_value_or_raises_the_error():
    assert Background(lambda x: x + 1, 1).result() == 2

    def fails():
        raise ValueError("bad field = 3")

    job = Background(fails)
    job.wait()  # ignores it
    with pytest.raises(ValueError, match="bad field = 3"):
        job.result()
    assert np.isfinite(Background(np.sqrt, 2.0).result())
    import threading

    gate = threading.Event()
    slow = Background(gate.wait)
    with pytest.raises(TimeoutError, match="not finished within 0.05 s"):
        slow.result(timeout=0.05)
    gate.set()
    assert slow.result(timeout=5) is True

"""What the suite observes of a program compiled for one run (granjax._xla.ONE_RUN): the
compile options of each program XLA is asked for, and the ``once`` of each group's
simulation that the calibration asks for."""

import contextlib

from granjax.calibration import _residuals


@contextlib.contextmanager
def compile_options_seen():
    """``[(module name, {option: value})]`` of every program compiled inside (or taken from
    the compilation cache: the request is the same), in order."""
    from jax._src import compiler

    seen, compile_or_get_cached = [], compiler.compile_or_get_cached

    def spy(backend, computation, devices, compile_options, *args, **kwargs):
        name = str(computation.operation.attributes["sym_name"]).strip('"')
        seen.append((name, dict(compile_options.env_option_overrides)))
        return compile_or_get_cached(backend, computation, devices, compile_options, *args, **kwargs)

    compiler.compile_or_get_cached = spy
    try:
        yield seen
    finally:
        compiler.compile_or_get_cached = compile_or_get_cached


@contextlib.contextmanager
def once_asked():
    """``(program, once)`` of each of the calibration's group programs called inside: a
    group's trajectories (``simulate_group``), an uncertainty's bands
    (``group_values_of_each``)."""
    asked, call_exported = [], _residuals.call_exported

    def spy(name, *args, once=False, **kwargs):
        asked.append((name, once))
        return call_exported(name, *args, once=once, **kwargs)

    _residuals.call_exported = spy
    try:
        yield asked
    finally:
        _residuals.call_exported = call_exported


@contextlib.contextmanager
def once_used(module, name):
    """How the :func:`granjax._jit.filter_jit` function ``module.name`` is called inside:
    ``True`` for each call compiled for one run (its ``once``), ``False`` for each plain
    call."""
    jitted, used = getattr(module, name), []

    class Spy:
        def __call__(self, *args, **kwargs):
            used.append(False)
            return jitted(*args, **kwargs)

        def once(self, *args, **kwargs):
            used.append(True)
            return jitted.once(*args, **kwargs)

    setattr(module, name, Spy())
    try:
        yield used
    finally:
        setattr(module, name, jitted)

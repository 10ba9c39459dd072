"""The private surface granjax leans on (granjax/_private.py) still holds on the installed
JAX and equinox: each check fails where a new release moved it, instead of granjax
quietly taking its fallback. And no other module names a private module of either."""

import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

from granjax import _private

PKG = Path(__file__).resolve().parents[1] / "granjax"


def test_jax_keeps_its_backends_where_granjax_reads_them():
    from jax._src import xla_bridge

    assert hasattr(xla_bridge, "_backends"), "JAX moved xla_bridge._backends: update granjax/_private.py"
    code = ("from granjax import _private; before = _private.backend_started(); import jax.numpy as jnp; "
            "jnp.zeros(1).block_until_ready(); print(before, _private.backend_started())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "True"]


def test_jax_words_its_jvp_of_custom_vjp_error_as_granjax_reads_it():
    @jax.custom_vjp
    def f(x):
        return jnp.sin(x)

    f.defvjp(lambda x: (jnp.sin(x), x), lambda x, g: (g * jnp.cos(x),))
    with pytest.raises(TypeError) as info:
        jax.jvp(f, (1.0,), (1.0,))
    assert _private.is_jvp_of_custom_vjp(info.value), f"JAX reworded the error: {info.value}"
    assert not _private.is_jvp_of_custom_vjp(TypeError("unsupported operand"))


def test_equinox_keeps_its_error_mode_where_granjax_sets_it():
    mod = _private.equinox_errors()
    assert mod is not None and mod.EQX_ON_ERROR in ("raise", "nan", "breakpoint"), \
        "equinox moved EQX_ON_ERROR: update granjax/_private.py"


def test_no_other_module_names_a_private_module_of_jax_or_equinox():
    bad = []
    for path in PKG.rglob("*.py"):
        if path.name == "_private.py":
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            code = line.split("#")[0]
            if "jax._src" in code or "from equinox import _" in code or "equinox._" in code:
                bad.append(f"{path.relative_to(PKG.parent)}:{n}: {line.strip()}")
    assert not bad, bad


def test_jax_tells_granjax_whether_a_trace_is_active():
    from jax._src import core

    assert hasattr(core, "trace_state_clean"), "JAX moved trace_state_clean: update granjax/_private.py"
    assert _private.trace_state_clean() is True
    seen = []
    jax.jit(lambda x: seen.append(_private.trace_state_clean()) or x)(1.0)
    assert seen == [False]

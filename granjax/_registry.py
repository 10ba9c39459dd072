"""Names of laws, nu-laws and stiffness laws, and ``module:attribute`` references."""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import sys
from pathlib import Path

from ._errors import ConfigError
from ._evesque import EvesqueAnisotropic, EvesqueIsotropic
from ._law import AbstractLaw
from ._nu import AbstractNuLaw, CallableNu, PowerNu, Rowe, RoweDissipation, SchofieldWroth
from ._stiffness import AbstractStiffness, CallableStiffness, DensityStiffness, PowerStiffness

LAWS = {"evesque": EvesqueIsotropic, "evesque_anisotropic": EvesqueAnisotropic}
NU_LAWS = {
    "rowe": Rowe,
    "rowe_dissipation": RoweDissipation,
    "schofield_wroth": SchofieldWroth,
    "power": PowerNu,
}
STIFFNESS = {"density": DensityStiffness, "power": PowerStiffness}


def register_law(name, factory):
    """Make ``factory(**options) -> AbstractLaw`` available under ``name``."""
    LAWS[name] = factory


def resolve_reference(ref: str, field: str):
    """Import ``module:attribute`` or ``path/to/file.py:attribute``."""
    if ":" not in ref:
        raise ConfigError(f"{field} = {ref!r}: expected a registered name or 'module:attribute'")
    mod_name, attr = ref.rsplit(":", 1)
    try:
        if mod_name.endswith(".py"):
            path = Path(mod_name).resolve()
            if not path.exists():
                raise ConfigError(f"{field} = {ref!r}: file {str(path)!r} not found")
            spec = importlib.util.spec_from_file_location(path.stem, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules.setdefault(path.stem, module)
            spec.loader.exec_module(module)
        else:
            module = importlib.import_module(mod_name)
    except ConfigError:
        raise
    except Exception as exc:  # noqa: BLE001 - report any import failure with the field
        raise ConfigError(f"{field} = {ref!r}: cannot import {mod_name!r}: {exc}") from exc
    try:
        return getattr(module, attr)
    except AttributeError as exc:
        raise ConfigError(f"{field} = {ref!r}: {mod_name!r} has no attribute {attr!r}") from exc


def _instantiate(obj, base, field):
    if inspect.isclass(obj) and issubclass(obj, base):
        return obj()
    if isinstance(obj, base):
        return obj
    return None


def make_nu_law(spec, names=("M",)) -> AbstractNuLaw:
    if isinstance(spec, AbstractNuLaw):
        return spec
    if spec in NU_LAWS:
        return NU_LAWS[spec]()
    if not isinstance(spec, str) or ":" not in spec:
        raise ConfigError(f"law.nu = {spec!r}: unknown nu-law; use one of {', '.join(NU_LAWS)} or 'module:attribute'")
    obj = resolve_reference(spec, "law.nu")
    inst = _instantiate(obj, AbstractNuLaw, "law.nu")
    if inst is not None:
        return inst
    if callable(obj):
        return CallableNu(fn=obj, names=tuple(names))
    raise ConfigError(f"law.nu = {spec!r}: not a nu-law or a callable")


def make_stiffness(spec, names=()) -> AbstractStiffness:
    if isinstance(spec, AbstractStiffness):
        return spec
    if spec in STIFFNESS:
        return STIFFNESS[spec]()
    if not isinstance(spec, str) or ":" not in spec:
        raise ConfigError(
            f"law.stiffness = {spec!r}: unknown stiffness law; use one of {', '.join(STIFFNESS)} or 'module:attribute'"
        )
    obj = resolve_reference(spec, "law.stiffness")
    inst = _instantiate(obj, AbstractStiffness, "law.stiffness")
    if inst is not None:
        return inst
    if callable(obj):
        return CallableStiffness(fn=obj, names=tuple(names))
    raise ConfigError(f"law.stiffness = {spec!r}: not a stiffness law or a callable")


def make_law(name, nu="rowe", stiffness="density", unloading=True, nu_params=("M",),
             stiffness_params=(), **options) -> AbstractLaw:
    """Build a law from its registered name (or ``module:attribute``) and options."""
    if name in ("evesque", "evesque_anisotropic"):
        if options:
            raise ConfigError(f"law: unknown option(s) {', '.join(sorted(options))} for law {name!r}")
        return LAWS[name](
            nu_law=make_nu_law(nu, nu_params),
            stiffness=make_stiffness(stiffness, stiffness_params),
            unloading=bool(unloading),
        )
    if name in LAWS:
        try:
            return LAWS[name](**options)
        except TypeError as exc:
            raise ConfigError(f"law {name!r}: bad options {options}: {exc}") from exc
    if isinstance(name, str) and ":" in name:
        obj = resolve_reference(name, "law.name")
        if inspect.isclass(obj) and issubclass(obj, AbstractLaw):
            return obj(**options)
        if isinstance(obj, AbstractLaw):
            return obj
        if callable(obj):
            law = obj(**options)
            if isinstance(law, AbstractLaw):
                return law
        raise ConfigError(f"law.name = {name!r}: not a granjax law (AbstractLaw subclass or instance)")
    raise ConfigError(f"law.name = {name!r}: unknown law; use one of {', '.join(sorted(LAWS))} or 'module:attribute'")

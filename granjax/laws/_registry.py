"""Names of laws, nu-laws and stiffness laws, and ``module:attribute`` references."""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import sys
from pathlib import Path

from .._status import ConfigError
from ._camclay import CamClay, modified_cam_clay, original_cam_clay
from ._evesque import EvesqueAnisotropic, EvesqueCompression, EvesqueInducedAnisotropy, EvesqueIsotropic
from ._base import AbstractLaw
from ._hypoplastic import Hypoplastic, HypoplasticIGS
from ._nu import AbstractNuLaw, BrokenRowe, CallableNu, PowerNu, Rowe, rowe_by_dissipation, schofield_wroth, StateRowe
from ._stiffness import AbstractStiffness, CallableStiffness, DensityStiffness, HyperbolicStiffness, PowerStiffness

LAWS = {
    "evesque": EvesqueIsotropic,
    "evesque_anisotropic": EvesqueAnisotropic,
    "evesque_induced": EvesqueInducedAnisotropy,
    "evesque_compression": EvesqueCompression,
    "mcc": modified_cam_clay,
    "occ": original_cam_clay,
    "camclay": CamClay,
    "hypoplastic": Hypoplastic,
    "hypoplastic_igs": HypoplasticIGS,
}
NU_LAWS = {
    "rowe": Rowe,
    "rowe_dissipation": rowe_by_dissipation,
    "schofield_wroth": schofield_wroth,
    "power": PowerNu,
    "broken_rowe": BrokenRowe,
    "state_rowe": StateRowe,
}
STIFFNESS = {"density": DensityStiffness, "hyperbolic": HyperbolicStiffness, "power": PowerStiffness}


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


def _make_component(spec, registry, base, wrap, names, field, kind):
    """A registered name, an instance, or ``module:attribute`` (class, instance or callable)."""
    if isinstance(spec, base):
        return spec
    if isinstance(spec, str) and spec in registry:
        return registry[spec]()
    if not isinstance(spec, str) or ":" not in spec:
        raise ConfigError(f"{field} = {spec!r}: unknown {kind}; use one of {', '.join(registry)} or 'module:attribute'")
    obj = resolve_reference(spec, field)
    if inspect.isclass(obj) and issubclass(obj, base):
        return obj()
    if isinstance(obj, base):
        return obj
    if callable(obj):
        return wrap(fn=obj, names=tuple(names))
    raise ConfigError(f"{field} = {spec!r}: not a {kind} or a callable")


def make_nu_law(spec, names=("M",)) -> AbstractNuLaw:
    return _make_component(spec, NU_LAWS, AbstractNuLaw, CallableNu, names, "law.nu", "nu-law")


def make_stiffness(spec, names=()) -> AbstractStiffness:
    return _make_component(spec, STIFFNESS, AbstractStiffness, CallableStiffness, names,
                           "law.stiffness", "stiffness law")


def make_law(name, nu="rowe", stiffness="density", unloading=True, nu_params=("M",),
             stiffness_params=(), **options) -> AbstractLaw:
    """Build a law from its registered name (or ``module:attribute``) and options."""
    if name in ("evesque", "evesque_anisotropic", "evesque_induced", "evesque_compression"):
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

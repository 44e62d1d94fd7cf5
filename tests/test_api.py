"""API conventions for every public function in every jaxfx module (as dm_pix's api_test):
a docstring, presence in ``__all__``, and options passed by keyword only."""

import importlib
import inspect
import pkgutil

import equinox as eqx
import pytest

import jaxfx

MODULES = sorted(
    m.name for m in pkgutil.walk_packages(jaxfx.__path__, prefix="jaxfx.") if not m.name.split(".")[-1].startswith("_")
)
# Positional parameters that may carry a default: optional *inputs* (None), the params
# pytree, and look_at's up vector. Anything else with a default is an option and must
# be keyword-only.
POSITIONAL_DEFAULT_NAMES = {"params", "up"}


def _public(module):
    for name in getattr(module, "__all__", ()):
        yield name, getattr(module, name)


@pytest.mark.parametrize("modname", MODULES)
def test_module_has_docstring_and_all(modname):
    module = importlib.import_module(modname)
    assert module.__doc__ and module.__doc__.strip(), f"{modname} has no module docstring"
    if modname in ("jaxfx.cli",):
        return
    assert hasattr(module, "__all__"), f"{modname} defines no __all__"
    for name in module.__all__:
        assert hasattr(module, name), f"{modname}.__all__ names {name!r}, which does not exist"
    defined_here = [
        n
        for n, obj in vars(module).items()
        if not n.startswith("_")
        and (inspect.isfunction(obj) or inspect.isclass(obj))
        and getattr(obj, "__module__", None) == modname
    ]
    missing = sorted(set(defined_here) - set(module.__all__))
    assert not missing, f"{modname}: public names missing from __all__: {missing}"


def _functions():
    for modname in MODULES:
        module = importlib.import_module(modname)
        for name, obj in _public(module):
            if inspect.isfunction(obj):
                yield pytest.param(obj, id=f"{modname}.{name}")


@pytest.mark.parametrize("fn", list(_functions()))
def test_public_function_conventions(fn):
    assert fn.__doc__ and len(fn.__doc__.strip()) > 20, f"{fn.__qualname__} needs a real docstring"
    sig = inspect.signature(fn)
    for p in sig.parameters.values():
        if p.kind is not p.POSITIONAL_OR_KEYWORD or p.default is p.empty:
            continue
        ok = p.default is None or p.name in POSITIONAL_DEFAULT_NAMES or isinstance(p.default, eqx.Module)
        assert ok, f"{fn.__module__}.{fn.__qualname__}: option {p.name!r}={p.default!r} must be keyword-only"


@pytest.mark.parametrize("modname", MODULES)
def test_public_classes_documented(modname):
    module = importlib.import_module(modname)
    for name, obj in _public(module):
        if inspect.isclass(obj):
            assert obj.__doc__ and obj.__doc__.strip(), f"{modname}.{name} has no docstring"


def test_version():
    assert isinstance(jaxfx.__version__, str) and jaxfx.__version__.count(".") == 2

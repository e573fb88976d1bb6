"""Every public module, class, function and method of uascma has a docstring."""

import importlib
import inspect
import pkgutil

import uascma


def public_objects():
    for info in pkgutil.walk_packages(uascma.__path__, "uascma."):
        if any(part.startswith("_") for part in info.name.split(".")):
            continue
        if info.name.startswith("uascma.envs"):
            try:
                import gymnasium  # noqa: F401
            except ImportError:
                continue
        module = importlib.import_module(info.name)
        yield info.name, module
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != info.name:
                continue
            if inspect.isclass(obj) or inspect.isfunction(obj):
                yield f"{info.name}.{name}", obj
            if inspect.isclass(obj):
                for attr, member in vars(obj).items():
                    if not attr.startswith("_") and inspect.isfunction(member):
                        yield f"{info.name}.{name}.{attr}", member


def test_every_public_object_has_a_docstring():
    # a method that overrides a documented one is documented by it, as help() and pydoc show
    # it (inspect.getdoc looks the name up along the class's bases)
    missing = [name for name, obj in public_objects() if not (inspect.getdoc(obj) or "").strip()]
    assert not missing, "no docstring: " + ", ".join(missing)


def test_top_level_api_resolves():
    for name in uascma.__all__:
        assert getattr(uascma, name) is not None, name

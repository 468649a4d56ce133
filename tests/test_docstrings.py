"""Every public function and class of the API reference has a docstring that documents
each of its parameters (numpydoc ``Parameters``), and the reference builds without warnings.

The scope is ``docs/build_api.py``'s ``MODULES``: for each, the objects of its
``__all__`` (functions, classes, and the public methods classes define or inherit from
the project), with the class's constructor parameters documented in the class docstring.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import inspect
import re
import runpy
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_BUILD = runpy.run_path(str(ROOT / "docs" / "build_api.py"))
#: The reference's modules, with the submodules a package lists in ``__all__`` (sqp_tube.model, .paths).
MODULES = tuple(_BUILD["MODULES"]) + tuple(
    f"{pkg}.{name}"
    for pkg in _BUILD["MODULES"]
    for name in getattr(importlib.import_module(pkg), "__all__", ())
    if inspect.ismodule(getattr(importlib.import_module(pkg), name, None)) and f"{pkg}.{name}" not in _BUILD["MODULES"]
)
PROJECT = ("sqp_tube", "solvers")
SECTION = re.compile(r"^(\w[\w ]*)\n-{3,}\n", re.M)


def sections(doc: str) -> dict[str, str]:
    """numpydoc sections of a cleaned docstring: title -> body."""
    parts = SECTION.split(doc)
    return {parts[i].strip(): parts[i + 1] for i in range(1, len(parts) - 1, 2)}


def documented_names(doc: str, section: str = "Parameters") -> set[str]:
    """Names listed at the left margin of a section (``a, b : type`` lines)."""
    names: set[str] = set()
    for line in sections(doc).get(section, "").splitlines():
        if line and not line[0].isspace():
            head = line.split(" : ", 1)[0].rstrip(":").strip()
            names.update(n.strip().lstrip("*") for n in head.split(","))
    return names


def parameters(func) -> list[str]:
    try:
        sig = inspect.signature(func)
    except (TypeError, ValueError):
        return []
    return [p for p in sig.parameters if p not in ("self", "cls")]


def public_objects():
    """``(qualified name, object, owner class or None)`` of the API reference."""
    seen: set[int] = set()
    for modname in MODULES:
        mod = importlib.import_module(modname)
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name)
            if id(obj) in seen or not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            if not getattr(obj, "__module__", "").startswith(PROJECT):
                continue
            seen.add(id(obj))
            yield f"{obj.__module__}.{obj.__qualname__}", obj, None
            if inspect.isclass(obj):
                for klass in obj.__mro__:
                    if not klass.__module__.startswith(PROJECT):
                        continue
                    for mname, member in vars(klass).items():
                        if mname.startswith("_") or not inspect.isfunction(member) or id(member) in seen:
                            continue
                        if member.__doc__ is None and any(mname in vars(b) for b in klass.__mro__[1:]):
                            continue  # an override documented where it is declared
                        seen.add(id(member))
                        yield f"{klass.__module__}.{klass.__qualname__}.{mname}", member, klass


def problems() -> list[str]:
    out = []
    for qual, obj, _owner in public_objects():
        doc = inspect.getdoc(obj)
        if not doc:
            out.append(f"{qual}: no docstring")
            continue
        if inspect.isclass(obj):
            if issubclass(obj, BaseException) or dataclasses.is_dataclass(obj):
                # exceptions take a message; dataclass fields are documented as Attributes
                fields = {f.name for f in dataclasses.fields(obj)} if dataclasses.is_dataclass(obj) else set()
                listed = documented_names(doc, "Attributes") | documented_names(doc, "Parameters")
                for base in obj.__mro__[1:]:  # fields documented on a public base class
                    if base.__module__.startswith(PROJECT) and not base.__name__.startswith("_"):
                        listed |= documented_names(inspect.getdoc(base) or "", "Attributes")
                missing = sorted(f for f in fields if not f.startswith("_") and f not in listed)
                if missing:
                    out.append(f"{qual}: fields not documented: {missing}")
                continue
            func, listed = obj.__init__, documented_names(doc) | documented_names(
                inspect.getdoc(obj.__init__) or "" if "__init__" in vars(obj) else ""
            )
            if not getattr(func, "__module__", "").startswith(PROJECT):
                continue
        else:
            func, listed = obj, documented_names(doc)
        missing = [p for p in parameters(func) if p not in listed]
        if missing:
            out.append(f"{qual}: parameters not documented: {missing}")
    return out


def test_public_api_is_documented():
    found = problems()
    assert not found, f"{len(found)} documentation problems:\n" + "\n".join(found)


def test_checker_catches_a_missing_docstring_and_an_undocumented_parameter():
    def good(a, b=1):
        """Do.

        Parameters
        ----------
        a, b : int
            Numbers.
        """

    def bad(a, c):
        """Do.

        Parameters
        ----------
        a : int
        """

    assert documented_names(inspect.getdoc(good)) == {"a", "b"}
    assert [p for p in parameters(bad) if p not in documented_names(inspect.getdoc(bad))] == ["c"]


@pytest.mark.skipif(importlib.util.find_spec("pdoc") is None, reason="pdoc is in the dev extra")
def test_api_reference_builds_without_warnings(tmp_path):
    build = runpy.run_path(str(ROOT / "docs" / "build_api.py"))
    index = build["build"](tmp_path / "api")
    html = index.read_text(encoding="utf-8")
    assert "sqp_tube" in html and (tmp_path / "api" / "sqp_tube" / "records.html").exists()
    page = (tmp_path / "api" / "sqp_tube" / "records.html").read_text(encoding="utf-8")
    assert "to_pandas" in page and "tau_u" in page


def test_help_shows_the_config_fields():
    import pydoc

    from sqp_tube.config import TubeMPCConfig

    text = pydoc.render_doc(TubeMPCConfig, renderer=pydoc.plaintext)
    for f in dataclasses.fields(TubeMPCConfig):
        assert f"{f.name} : " in text, f.name
    assert "Horizon N1 of Problem 1 (nominal MPC)." in text

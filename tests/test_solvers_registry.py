"""Acceptance 6a: the registry (get / available / error messages)."""

from __future__ import annotations

import pytest

import solvers
from solvers.base import QPBackend, QPSettings


def test_available_lists_importable_backends():
    names = solvers.available()
    assert "osqp" in names and "clarabel" in names
    import qpsolvers

    everything = solvers.available(include_failing=True)
    assert {f"qpsolvers:{s}" for s in qpsolvers.available_solvers} <= set(everything)
    # available() keeps only the back-ends that pass the self-check, and says why the others fail
    assert set(names) == set(everything) - set(solvers.failing())


@pytest.mark.parametrize("name", solvers.available())
def test_get_every_available_backend(name: str):
    backend = solvers.get(name, eps_abs=1e-7, max_iter=77, rho=0.2) if name == "osqp" else \
        solvers.get(name, eps_abs=1e-7, max_iter=77)
    assert isinstance(backend, QPBackend)
    assert backend.name == name
    assert backend.settings.eps_abs == 1e-7 and backend.settings.max_iter == 77
    assert backend.stateful == (not name.startswith("qpsolvers:"))
    assert backend.supports_cones == (name == "clarabel")


def test_unknown_settings_go_to_options():
    backend = solvers.get("osqp", rho=0.3, time_limit=0.5)
    assert backend.settings.options == {"rho": 0.3}
    assert backend.settings.time_limit == 0.5
    base = QPSettings(eps_abs=1e-3)
    assert solvers.get("clarabel", settings=base, max_iter=10).settings.eps_abs == 1e-3


def test_unknown_name_lists_available():
    with pytest.raises(ValueError) as err:
        solvers.get("gurobo")
    msg = str(err.value)
    assert "gurobo" in msg
    for name in solvers.available():
        assert name in msg


def test_missing_qpsolvers_solver_gives_install_hint():
    import qpsolvers

    if "highs" in qpsolvers.available_solvers:
        pytest.skip("highs is installed here")
    with pytest.raises(ValueError, match=r"pip install highspy") as err:
        solvers.get("qpsolvers:highs")
    assert "qpsolvers:proxqp" in str(err.value) or "osqp" in str(err.value)


def test_unknown_qpsolvers_solver():
    with pytest.raises(ValueError, match="knows no solver"):
        solvers.get("qpsolvers:nope")


def test_missing_native_backend(monkeypatch):
    import solvers as registry

    monkeypatch.setattr(registry, "_importable", lambda module: module != "osqp")
    assert "osqp" not in registry.available()
    with pytest.raises(ValueError, match=r"pip install osqp"):
        registry.get("osqp")


def test_name_type_checked():
    with pytest.raises(TypeError):
        solvers.get(3)  # type: ignore[arg-type]


def test_reexports():
    for attr in ("QPBackend", "QPResult", "QPStatus", "QPSettings", "SOCBlocks", "get",
                 "available"):
        assert hasattr(solvers, attr)

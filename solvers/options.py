"""Validation of ``QPSettings.options`` against a solver's own settings object.

A back-end's extra options go to the solver by name; a wrong name or a wrong type
would otherwise surface at the first setup or solve, deep inside the solver's
extension (a pybind11 ``TypeError`` listing C++ signatures). :func:`check_against`
tries each option on a fresh settings object of the solver at construction and names
the option: a ``ValueError`` for an unknown name (listing the known ones), a
``TypeError`` for a value the solver does not take.

>>> class Settings:
...     max_iter = 10
>>> check_against(Settings(), {"max_iter": 20}, "Toy")
>>> check_against(Settings(), {"maxiter": 20}, "Toy")
Traceback (most recent call last):
...
ValueError: qp_options: unknown Toy setting 'maxiter'; known: max_iter
"""

from __future__ import annotations

from typing import Any

__all__ = ["check_against"]


def check_against(settings_obj: Any, options: dict[str, Any], solver: str) -> None:
    """Set every ``options`` entry on ``settings_obj`` (a throw-away settings object of
    ``solver``); the first bad one raises, naming it."""
    known = sorted(
        a for a in dir(settings_obj) if not a.startswith("_") and not callable(getattr(settings_obj, a))
    )
    for key, value in options.items():
        if not isinstance(key, str) or key not in known:
            raise ValueError(f"qp_options: unknown {solver} setting {key!r}; known: {', '.join(known)}")
        expected = type(getattr(settings_obj, key)).__name__
        try:
            setattr(settings_obj, key, value)
        except (TypeError, ValueError) as exc:
            raise TypeError(
                f"qp_options[{key!r}]: {solver} setting {key!r} takes a {expected}, got {value!r}"
            ) from exc

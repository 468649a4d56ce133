"""Vehicle parameters (design §1): the Falcon AUV of the paper's reference [15]."""

from __future__ import annotations

import json
import math
import os
import pathlib
import tomllib
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["AUVParams"]


@dataclass(frozen=True, slots=True)
class AUVParams:
    """Parameters of the 3-DOF planar AUV model (paper eqs. 1–4, 14–15).

    All defaults are the Falcon AUV values of design §1. The object is immutable
    and validated at construction; derived arrays (``mass_matrix_diag``,
    ``tau_min``, ``tau_max``) are computed once.

    Parameters
    ----------
    m_x, m_y, m_psi : float
        Inertia ``M_x`` (kg), ``M_y`` (kg), ``M_ψ`` (kg m²) including added mass.
    x_u, y_v, n_r : float
        Linear damping coefficients ``X_u``, ``Y_v``, ``N_r``.
    d_u, d_v, d_r : float
        Quadratic damping coefficients ``D_u``, ``D_v``, ``D_r``.
    f_u_max, f_v_max, f_r_max : float
        Upper thrust limits (N, N, N m).
    f_u_min, f_v_min, f_r_min : float or None
        Lower thrust limits; ``None`` means the negated upper limit.

    Raises
    ------
    ValueError
        If a mass is not positive, a damping coefficient is negative, a value is
        not finite, or a lower limit is not below its upper limit (or above zero).
    """

    m_x: float = 283.6
    m_y: float = 593.2
    m_psi: float = 29.0
    x_u: float = 26.9
    y_v: float = 35.8
    n_r: float = 3.5
    d_u: float = 241.3
    d_v: float = 503.8
    d_r: float = 76.9
    f_u_max: float = 2000.0
    f_v_max: float = 2000.0
    f_r_max: float = 1000.0
    f_u_min: float | None = None
    f_v_min: float | None = None
    f_r_min: float | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(
                value, (int, float, np.floating, np.integer)
            ):
                raise TypeError(f"AUVParams.{f.name} must be a real number, got {value!r}")
            if not math.isfinite(float(value)):
                raise ValueError(f"AUVParams.{f.name} must be finite, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        for name in ("m_x", "m_y", "m_psi"):
            if getattr(self, name) <= 0.0:
                raise ValueError(
                    f"AUVParams.{name} (inertia) must be positive, got {getattr(self, name)}"
                )
        for name in ("x_u", "y_v", "n_r", "d_u", "d_v", "d_r"):
            if getattr(self, name) < 0.0:
                raise ValueError(
                    f"AUVParams.{name} (damping) must be non-negative, got {getattr(self, name)}"
                )
        for axis in ("u", "v", "r"):
            hi = getattr(self, f"f_{axis}_max")
            lo = getattr(self, f"f_{axis}_min")
            if hi <= 0.0:
                raise ValueError(
                    f"AUVParams.f_{axis}_max (thrust limit) must be positive, got {hi}"
                )
            if lo is None:
                object.__setattr__(self, f"f_{axis}_min", -hi)
            elif lo >= 0.0:
                raise ValueError(
                    f"AUVParams.f_{axis}_min (thrust limit) must be negative so that zero thrust "
                    f"is admissible, got {lo}"
                )

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> AUVParams:
        """Parameters from a TOML (``.toml``) or JSON file of field names and numbers.

        Missing fields keep the Falcon defaults; a TOML file may hold them at its top
        level or in an ``[auv]`` table.

        Raises
        ------
        ValueError
            For another suffix, a file that does not parse, or an unknown field name.
        """
        p = pathlib.Path(path)
        if p.suffix.lower() not in (".toml", ".json"):
            raise ValueError(f"AUVParams.from_file: {p} must end in .toml or .json")
        text = p.read_bytes()
        try:
            if p.suffix.lower() == ".toml":
                data = tomllib.loads(text.decode("utf-8"))
                data = data.get("auv", data)
            else:
                data = json.loads(text)
        except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"AUVParams.from_file: cannot parse {p}: {exc}") from exc
        if not isinstance(data, dict):
            raise ValueError(f"AUVParams.from_file: {p} must hold a table of fields, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"AUVParams.from_file: unknown field(s) {unknown} in {p}; known: {sorted(known)}")
        return cls(**data)

    @property
    def mass_matrix_diag(self) -> np.ndarray:
        """Diagonal of ``M = diag(M_x, M_y, M_ψ)``, shape (3,)."""
        return np.array([self.m_x, self.m_y, self.m_psi])

    @property
    def kernel_vector(self) -> np.ndarray:
        """``[M_x, M_y, M_ψ, X_u, Y_v, N_r, D_u, D_v, D_r]``: the parameter vector of the
        compiled kernels (:mod:`sqp_tube.kernels`), shape (9,)."""
        return np.array(
            [self.m_x, self.m_y, self.m_psi, self.x_u, self.y_v, self.n_r, self.d_u, self.d_v, self.d_r],
            dtype=float,
        )

    @property
    def tau_max(self) -> np.ndarray:
        """Upper thrust limits ``F_max``, shape (3,)."""
        return np.array([self.f_u_max, self.f_v_max, self.f_r_max])

    @property
    def tau_min(self) -> np.ndarray:
        """Lower thrust limits ``F_min``, shape (3,)."""
        return np.array([self.f_u_min, self.f_v_min, self.f_r_min], dtype=float)

    @property
    def linear_damping(self) -> np.ndarray:
        """``[X_u, Y_v, N_r]``, shape (3,)."""
        return np.array([self.x_u, self.y_v, self.n_r])

    @property
    def quadratic_damping(self) -> np.ndarray:
        """``[D_u, D_v, D_r]``, shape (3,)."""
        return np.array([self.d_u, self.d_v, self.d_r])

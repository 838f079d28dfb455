"""Vehicle models of the thesis: the unicycle robots (ch. 3, 4, 6) and the planar AUV.

Notation follows the thesis (X. Xiang, ch. 3 and 5): body velocities ``nu = (u, v, r)``
(surge m/s, sway m/s, yaw rate rad/s), generalized forces ``tau = (tau_u, tau_v, tau_r)``
(N, N, N m). The AUV model is the simplified horizontal-plane model (5.10), fully
actuated (5.28) when ``tau_v`` is not zero::

    m_u udot = tau_u + m_v v r - d_u u
    m_v vdot = tau_v - m_u u r - d_v v
    m_r rdot = tau_r + m_uv u v - d_r r

with ``m_u = m - X_udot``, ``m_v = m - Y_vdot``, ``m_r = I_z - N_rdot``,
``m_uv = m_u - m_v`` and ``d_u = -X_u - X_|u|u |u|`` (and likewise for v and r).

The same functions are used by the onboard controller (its internal model) and by the
truth plant in ``vehicle_sim`` (possibly with other parameters, for mismatch studies).

The unicycle (3.13), (3.15) is ``m udot = F``, ``I rdot = N``, ``v = 0``: it is the special
case of the same interface with ``tau_u = F``, ``tau_r = N`` and no sway.

What the INFANTE preset keeps: Table 6.1 lists the couplings Y_r, N_v, N_|v|v and X_vv.
The simplified model (5.10), on which every law of chapter 5 and 6 is designed, has no
such terms, so the design preset ``INFANTE`` drops them (and says so in
``AUVParams.notes``). INFANTE's table has no linear surge damping (X_u = 0) and no
quadratic yaw damping (N_|r|r = 0).

The full model (``INFANTE_FULL``, preset ``"infante-full"``): the truth plant of a
study that shows the laws on a model they were not designed on. It is (5.28) plus the
four couplings, each multiplying the velocity product that the table's unit gives it
(Y_r in kg: ``u r``; N_v in kg: ``u v``; N_|v|v in kg: ``|v| v``; X_vv in kg/m: ``v^2``),
as in the speed-scaled manoeuvring models of Fossen (2011, ch. 7) and Silvestre (2000)::

    m_u udot = tau_u + m_v v r - d_u u + X_vv v^2
    m_v vdot = tau_v - m_u u r - d_v v + Y_r u r
    m_r rdot = tau_r + m_uv u v - d_r r + N_v u v + N_|v|v |v| v

The linear damping terms are kept as in (5.10) (``Y_v v``, ``N_r r``: the project's
reading of the table, unchanged), so the full model differs from the design model by
exactly the four terms the issue names.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np

__all__ = [
    "VehicleKind",
    "UnicycleParams",
    "AUVParams",
    "NotSternDominantError",
    "UNICYCLE_CH4",
    "UNICYCLE_CH6",
    "SIRENE",
    "INFANTE",
    "INFANTE_FULL",
    "PRESETS",
    "preset",
]


class VehicleKind(Enum):
    """Which equations of motion a parameter set belongs to."""

    UNICYCLE = "unicycle"
    AUV = "auv"


class NotSternDominantError(ValueError):
    """Raised when an AUV law is asked to run on a model with ``m_u / m_v >= 1``."""


def _check_positive(name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise TypeError(f"{name}: expected a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name}: expected a finite value > 0, got {value!r}")


def _check_finite(name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise TypeError(f"{name}: expected a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite value, got {value!r}")


@dataclass(frozen=True, slots=True)
class UnicycleParams:
    """Unicycle-type robot (3.13), (3.15).

    Parameters
    ----------
    mass_kg : float
        Mass m in kg (> 0).
    inertia_kg_m2 : float
        Moment of inertia I about the vertical axis in kg m^2 (> 0).
    wheel_radius_m, axle_half_length_m : float
        R and L of the wheel map ``u = R/2 (w_r + w_l)``, ``r = R/(2L) (w_r - w_l)``.
    name : str
        Label used in logs and reports.
    """

    mass_kg: float = 1.0
    inertia_kg_m2: float = 1.0
    wheel_radius_m: float = 0.05
    axle_half_length_m: float = 0.2
    name: str = "unicycle"

    kind = VehicleKind.UNICYCLE

    def __post_init__(self) -> None:
        _check_positive("mass_kg", self.mass_kg)
        _check_positive("inertia_kg_m2", self.inertia_kg_m2)
        _check_positive("wheel_radius_m", self.wheel_radius_m)
        _check_positive("axle_half_length_m", self.axle_half_length_m)

    # The common model interface -------------------------------------------------
    @property
    def m_u(self) -> float:
        return self.mass_kg

    @property
    def m_r(self) -> float:
        return self.inertia_kg_m2

    def nu_dot(self, u, v, r, tau_u, tau_v, tau_r):
        """Body accelerations ``(udot, vdot, rdot)``; the unicycle has no sway (vdot = 0)."""
        zero = np.zeros_like(np.asarray(u, dtype=float)) if np.ndim(u) else 0.0
        # (3.15): m udot = F, I rdot = N
        return tau_u / self.mass_kg, zero, tau_r / self.inertia_kg_m2

    def wheel_speeds(self, u: float, r: float) -> tuple[float, float]:
        """Wheel angular speeds ``(w_r, w_l)`` in rad/s for body speeds u, r (3.13 inverse)."""
        R, L = self.wheel_radius_m, self.axle_half_length_m
        # (3.13) inverted: u = R/2 (w_r + w_l), r = R/(2L) (w_r - w_l)
        return (u + L * r) / R, (u - L * r) / R

    def check_stern_dominant(self) -> None:  # pragma: no cover - trivial
        """Unicycles have no side-slip; nothing to check."""


@dataclass(frozen=True, slots=True)
class AUVParams:
    """Horizontal-plane AUV model (5.10, 5.28) in SNAME notation.

    All hydrodynamic derivatives carry the thesis's sign convention (added masses and
    damping derivatives are negative numbers).

    Parameters
    ----------
    mass_kg : float
        Rigid-body mass m in kg (> 0).
    inertia_kg_m2 : float
        Rigid-body yaw inertia I_z in kg m^2 (> 0).
    X_udot, Y_vdot, N_rdot : float
        Added masses in kg, kg and kg m^2 (<= 0).
    X_u, Y_v, N_r : float
        Linear damping in kg/s, kg/s and kg m^2/s (<= 0).
    X_uu, Y_vv, N_rr : float
        Quadratic damping X_|u|u, Y_|v|v (kg/m) and N_|r|r (kg m^2) (<= 0).
    length_m : float
        Vehicle length in m; the LOS look-ahead (5.5) uses it as L.
    name : str
        Label used in logs and reports.
    notes : str
        What the preset kept and dropped from its source table.
    Y_r, N_v, N_vv, X_vv : float
        The couplings of the full model (module docstring), any sign, default 0 (the
        simplified model 5.10): sway force per ``u r`` (kg), yaw moment per ``u v`` (kg),
        yaw moment per ``|v| v`` (N_|v|v, kg) and surge force per ``v^2`` (kg/m). Only
        the truth plant uses them (:meth:`nu_dot`); the laws are designed without.
    """

    mass_kg: float
    inertia_kg_m2: float
    X_udot: float
    Y_vdot: float
    N_rdot: float
    X_u: float = 0.0
    Y_v: float = 0.0
    N_r: float = 0.0
    X_uu: float = 0.0
    Y_vv: float = 0.0
    N_rr: float = 0.0
    length_m: float = 4.0
    name: str = "auv"
    notes: str = field(default="", compare=False)
    Y_r: float = 0.0
    N_v: float = 0.0
    N_vv: float = 0.0
    X_vv: float = 0.0

    kind = VehicleKind.AUV

    def __post_init__(self) -> None:
        _check_positive("mass_kg", self.mass_kg)
        _check_positive("inertia_kg_m2", self.inertia_kg_m2)
        _check_positive("length_m", self.length_m)
        for name in ("X_udot", "Y_vdot", "N_rdot", "X_u", "Y_v", "N_r", "X_uu", "Y_vv", "N_rr"):
            value = getattr(self, name)
            _check_finite(name, value)
            if value > 0.0:
                raise ValueError(
                    f"{name}: expected a value <= 0 (SNAME sign convention for added mass "
                    f"and damping), got {value!r}"
                )
        for name in ("Y_r", "N_v", "N_vv", "X_vv"):
            _check_finite(name, getattr(self, name))

    @property
    def is_full(self) -> bool:
        """Whether any coupling of the full model (Y_r, N_v, N_|v|v, X_vv) is not 0."""
        return bool(self.Y_r or self.N_v or self.N_vv or self.X_vv)

    # Lumped coefficients (5.10) ---------------------------------------------------
    @property
    def m_u(self) -> float:
        """Surge mass m - X_udot in kg."""
        return self.mass_kg - self.X_udot

    @property
    def m_v(self) -> float:
        """Sway mass m - Y_vdot in kg."""
        return self.mass_kg - self.Y_vdot

    @property
    def m_r(self) -> float:
        """Yaw inertia I_z - N_rdot in kg m^2."""
        return self.inertia_kg_m2 - self.N_rdot

    @property
    def m_uv(self) -> float:
        """m_u - m_v in kg (Munk moment coefficient)."""
        return self.m_u - self.m_v

    def d_u(self, u):
        """Surge damping coefficient -X_u - X_|u|u |u| in kg/s."""
        return -self.X_u - self.X_uu * np.abs(u)

    def d_v(self, v):
        """Sway damping coefficient -Y_v - Y_|v|v |v| in kg/s."""
        return -self.Y_v - self.Y_vv * np.abs(v)

    def d_r(self, r):
        """Yaw damping coefficient -N_r - N_|r|r |r| in kg m^2/s."""
        return -self.N_r - self.N_rr * np.abs(r)

    def d_u_dot(self, u, udot):
        """Time derivative of d_u: -X_|u|u sign(u) udot."""
        return -self.X_uu * np.sign(u) * udot

    def d_v_dot(self, v, vdot):
        """Time derivative of d_v: -Y_|v|v sign(v) vdot."""
        return -self.Y_vv * np.sign(v) * vdot

    def d_r_dot(self, r, rdot):
        """Time derivative of d_r: -N_|r|r sign(r) rdot."""
        return -self.N_rr * np.sign(r) * rdot

    def nu_dot(self, u, v, r, tau_u, tau_v, tau_r):
        """Body accelerations ``(udot, vdot, rdot)`` of (5.28); works on scalars or arrays."""
        # (5.28); with tau_v = 0 it is (5.10)
        if self.is_full:    # plus the couplings of the full model (module docstring)
            tau_u = tau_u + self.X_vv * v * v
            tau_v = tau_v + self.Y_r * u * r
            tau_r = tau_r + self.N_v * u * v + self.N_vv * np.abs(v) * v
        udot = (tau_u + self.m_v * v * r - self.d_u(u) * u) / self.m_u
        vdot = (tau_v - self.m_u * u * r - self.d_v(v) * v) / self.m_v
        rdot = (tau_r + self.m_uv * u * v - self.d_r(r) * r) / self.m_r
        return udot, vdot, rdot

    def scalar_nu_dot(self):
        """:meth:`nu_dot` for Python floats only, as a closure over the model's constants:
        the same operations in the same order (the same IEEE results), without numpy's
        per-call overhead on scalars or the properties' recomputation (the plant calls it
        8 times per control period)."""
        mu, mv, mr, muv = self.m_u, self.m_v, self.m_r, self.m_uv
        nXu, Xuu = -self.X_u, self.X_uu
        nYv, Yvv = -self.Y_v, self.Y_vv
        nNr, Nrr = -self.N_r, self.N_rr
        if self.is_full:
            Xvv, Yr, Nv, Nvv = self.X_vv, self.Y_r, self.N_v, self.N_vv

            def full_nu_dot(u, v, r, tau_u, tau_v, tau_r):
                # (5.28) plus the full model's couplings, the same operations as nu_dot
                tau_u = tau_u + Xvv * v * v
                tau_v = tau_v + Yr * u * r
                tau_r = tau_r + Nv * u * v + Nvv * abs(v) * v
                return ((tau_u + mv * v * r - (nXu - Xuu * abs(u)) * u) / mu,
                        (tau_v - mu * u * r - (nYv - Yvv * abs(v)) * v) / mv,
                        (tau_r + muv * u * v - (nNr - Nrr * abs(r)) * r) / mr)
            return full_nu_dot

        def nu_dot(u, v, r, tau_u, tau_v, tau_r):
            # (5.28), the same operations as nu_dot
            return ((tau_u + mv * v * r - (nXu - Xuu * abs(u)) * u) / mu,
                    (tau_v - mu * u * r - (nYv - Yvv * abs(v)) * v) / mv,
                    (tau_r + muv * u * v - (nNr - Nrr * abs(r)) * r) / mr)
        return nu_dot

    @property
    def mass_ratio(self) -> float:
        """m_u / m_v; below 1 the vehicle is stern-dominant."""
        return self.m_u / self.m_v

    def check_stern_dominant(self) -> None:
        """Refuse a model whose side-slip law (5.21), (5.22), (5.24), (5.25), (5.27) is ill-posed.

        The model-based side-slip derivative divides by ``1 - (m_u/m_v) cos^2 beta``,
        which vanishes at ``beta = 0`` unless ``m_u / m_v < 1``.

        Raises
        ------
        NotSternDominantError
            When ``m_u / m_v >= 1``; the message gives both masses.
        """
        if not self.mass_ratio < 1.0:
            raise NotSternDominantError(
                f"model {self.name!r} is not stern-dominant: m_u/m_v = {self.m_u:g}/{self.m_v:g} "
                f"= {self.mass_ratio:.4f}, but the AUV laws (5.21-5.27) need m_u/m_v < 1"
            )

    def with_changes(self, **changes) -> "AUVParams":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


#: Unicycle robot of chapter 4 (m = 1 kg, I = 1 kg m^2).
UNICYCLE_CH4 = UnicycleParams(mass_kg=1.0, inertia_kg_m2=1.0, name="unicycle-ch4")
#: Unicycle robots of chapter 6 (m = 9 kg, I = 0.1 kg m^2).
UNICYCLE_CH6 = UnicycleParams(mass_kg=9.0, inertia_kg_m2=0.1, name="unicycle-ch6")

#: SIRENE AUV, Table 5.1 (length 4 m).
SIRENE = AUVParams(
    mass_kg=4000.0, inertia_kg_m2=2600.0,
    X_udot=-290.0, Y_vdot=-310.0, N_rdot=-95.0,
    X_u=-360.0, Y_v=-420.0, N_r=-110.0,
    X_uu=-805.0, Y_vv=-1930.0, N_rr=-555.0,
    length_m=4.0, name="SIRENE",
    notes="Table 5.1, complete.",
)

#: INFANTE AUV, Table 6.1, reduced to the simplified model (5.10).
INFANTE = AUVParams(
    mass_kg=2234.5, inertia_kg_m2=2000.0,
    X_udot=-142.0, Y_vdot=-1715.0, N_rdot=-1350.0,
    X_u=0.0, Y_v=-346.0, N_r=-1427.0,
    X_uu=-35.4, Y_vv=-667.0, N_rr=0.0,
    length_m=4.5, name="INFANTE",
    notes=(
        "Table 6.1 reduced to (5.10): Y_r = 435, N_v = -686, N_|v|v = 443 and X_vv = -128.4 "
        "are dropped (the laws are designed on the simplified model); X_u and N_|r|r are "
        "not in the table and are 0. Length 4.5 m is INFANTE's hull length (not in the table)."
    ),
)

#: INFANTE AUV, Table 6.1 complete: the design model plus Y_r, N_v, N_|v|v and X_vv (a
#: truth plant for the laws designed on :data:`INFANTE`; module docstring). Same name, so
#: the thruster sizing and the envelopes keyed by it apply.
INFANTE_FULL = replace(
    INFANTE, Y_r=435.0, N_v=-686.0, N_vv=443.0, X_vv=-128.4,
    notes=(
        "Table 6.1 complete: (5.28) plus Y_r u r (Y_r = 435 kg), N_v u v (N_v = -686 kg), "
        "N_|v|v |v| v (443 kg) and X_vv v^2 (-128.4 kg/m); X_u = N_|r|r = 0 (not in the "
        "table). Length 4.5 m."
    ),
)

PRESETS: dict[str, UnicycleParams | AUVParams] = {
    "unicycle-ch4": UNICYCLE_CH4,
    "unicycle-ch6": UNICYCLE_CH6,
    "sirene": SIRENE,
    "infante": INFANTE,
    "infante-full": INFANTE_FULL,
}


def preset(name: str) -> UnicycleParams | AUVParams:
    """Look a vehicle preset up by name (case-insensitive).

    Raises
    ------
    ValueError
        Naming the unknown preset and the known ones.
    """
    key = name.strip().lower()
    if key not in PRESETS:
        raise ValueError(f"unknown vehicle model {name!r}; expected one of {sorted(PRESETS)}")
    return PRESETS[key]

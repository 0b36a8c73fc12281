"""The Formula 3 car of the paper (Appendix B.4, Tables 3-5), defined once, as data.

Every value cites its table. `F3` is the default car everywhere (`params=None`).
Surfaces (Appendix B.2) are grip multipliers applied on top of these values.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Pacejka:
    """Magic Formula coefficients of one axle (Table 4), dimensionless; slip in rad."""

    B: float
    C: float
    D: float
    E: float
    Sh: float
    Sv: float


@dataclass(frozen=True)
class CarParams:
    """Static vehicle parameters of the ODE model (Appendix C)."""

    # Table 3: engine
    rpm_min: float = 1700.0
    """Idle speed, rpm (Table 3)."""
    rpm_max: float = 7500.0
    """Rev limiter, rpm (Table 3)."""
    # Table 3: drivetrain
    gear_ratios: tuple[float, ...] = (2.75, 2.07, 1.667, 1.37, 1.17, 1.0)
    """Gear ratios of gears 1..6, - (Table 3 lists them as '0-6')."""
    final_drive: float = 2.833
    """Final drive ratio, - (Table 3)."""
    wheel_radius_m: float = 0.2785
    """Rear wheel radius, m (Table 3)."""
    # Table 3: chassis and geometry
    mass_kg: float = 570.0
    """Mass, kg (Table 3)."""
    yaw_inertia_kgm2: float = 1500.0
    """Yaw inertia I_z, kg m^2 (Table 3)."""
    gravity_mps2: float = 9.81
    """Gravity, m/s^2 (Table 3)."""
    cog_height_m: float = 0.28
    """CoG height h, m (Table 3)."""
    lf_m: float = 1.652
    """CoG to front axle, m (Table 3)."""
    lr_m: float = 1.148
    """CoG to rear axle, m (Table 3)."""
    # Table 3: brakes and steering
    brake_front_n: float = 6300.0
    """Front brake coefficient C_Bf: force at full brake, N (Table 3)."""
    brake_rear_n: float = 4800.0
    """Rear brake coefficient C_Br: force at full brake, N (Table 3)."""
    steer_ratio: float = 13.5
    """Steering-wheel to tyre angle ratio, - (Table 3)."""
    # Table 4: aerodynamics
    drag_coeff: float = 0.95
    """C_D, - (Table 4)."""
    downforce_coeff: float = 3.49
    """C_L, - (Table 4)."""
    air_density_kgpm3: float = 1.2
    """rho, kg/m^3 (Table 4)."""
    ref_area_m2: float = 1.0
    """Reference area S, m^2 (Table 4)."""
    front_downforce_split: float = 0.413
    """eta, fraction of downforce on the front axle (Table 4)."""
    # Table 4: tyres
    tire_front: Pacejka = field(default_factory=lambda: Pacejka(14.368, 1.38, 1.242, 0.0, 0.0, 0.0))
    """Front-axle Magic Formula (Table 4)."""
    tire_rear: Pacejka = field(
        default_factory=lambda: Pacejka(16.15, 0.9793, 1.6896, -0.5, 0.0, 0.0)
    )
    """Rear-axle Magic Formula (Table 4)."""
    long_capacity_front: float = 5.6
    """D_f^x: front longitudinal capacity per unit load, - (Table 4)."""
    long_capacity_rear: float = 1.2
    """D_r^x: rear longitudinal capacity per unit load, - (Table 4)."""
    # Table 5: full-throttle torque map
    torque_map_rpm: tuple[float, ...] = (
        0, 500, 1000, 1500, 2000, 2500, 3000, 3500,
        4000, 4500, 5000, 5500, 6000, 6500, 7000, 7500,
    )  # fmt: skip
    """Engine speed breakpoints, rpm (Table 5)."""
    torque_map_nm: tuple[float, ...] = (
        50, 70, 78, 100, 111, 144, 189, 239,
        302, 311, 320, 316, 292, 262, 238, 218,
    )  # fmt: skip
    """Full-throttle engine torque at each breakpoint, N m (Table 5)."""

    @property
    def wheelbase_m(self) -> float:
        """w_b = l_f + l_r, m (Appendix C.3)."""
        return self.lf_m + self.lr_m

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def digest(self) -> str:
        """Short SHA-256 of the parameter values: identifies the dynamics in dataset manifests."""
        blob = json.dumps(self.to_dict(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


F3 = CarParams()
"""The paper's Formula 3 car (Tables 3-5)."""

SURFACE_GRIP: dict[str, float] = {"optimal": 1.00, "green": 0.94, "dusty": 0.86}
"""Grip multipliers of the three Assetto Corsa surfaces (Appendix B.2)."""

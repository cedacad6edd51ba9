"""Involute geometry of a spur gear pair along its line of action (DESIGN §1, paper Fig. 1).

Conventions (core/exchange.py): the engagement position s is measured in mesh periods from the
start of active profile (SAP) of the pinion: at s = 0 a new tooth pair enters at the SAP (pinion
root side, gear tip), at s = contact_ratio it leaves at the pinion tip. The contact point C moves
along B1B2 by one base pitch per mesh period, so

    R1(s) = B1C = r1_sap + s * base_pitch,   R2(s) = B2C = B1B2 - R1(s),

R1, R2 being the radii of curvature of the involutes at C (equal to the roll distances). At cycle
position tau in [0, 1) pair j (j = 0, 1, ...) is at s = tau + j while s < contact_ratio.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import GearPair


@dataclass(frozen=True)
class MeshGeometry:
    """Derived geometry of the pair (SI units). Index 1 = pinion, 2 = gear."""
    rb1_m: float                 # base radii
    rb2_m: float
    ra1_m: float                 # tip (outside) radii
    ra2_m: float
    r1_pitch_radius_m: float     # operating pitch radii (centre distance split by the ratio)
    r2_pitch_radius_m: float
    operating_pressure_angle_deg: float
    line_of_action_m: float      # B1B2
    r1_sap_m: float              # R1 at the SAP: B1 to the start of active profile
    r1_tip_m: float              # R1 at the pinion tip (end of contact)
    r1_pitch_m: float            # R1 at the pitch point P: B1P = rb1 tan(phi')
    path_of_contact_m: float     # SAP to pinion tip along B1B2
    base_pitch_m: float
    contact_ratio: float         # profile contact ratio = path / base pitch
    roll_angle_pitch_deg: float  # pinion roll angle at the pitch point = tan(phi') in degrees
    pitch_position: float        # engagement position s of the pitch point [mesh periods]
    n_pairs: int                 # max number of pairs in contact = ceil(contact_ratio)
    teeth_pinion: int
    teeth_gear: int

    def r1_at(self, s):
        """R1 = B1C [m] at engagement position s (mesh periods from SAP)."""
        return self.r1_sap_m + np.asarray(s, dtype=float) * self.base_pitch_m

    def r2_at(self, s):
        """R2 = B2C = B1B2 - R1 [m] at engagement position s."""
        return self.line_of_action_m - self.r1_at(s)

    def pair_positions(self, tau):
        """(s, in_contact) arrays of shape (n_pairs, len(tau)): s = tau + j, in contact if s < contact_ratio."""
        tau = np.atleast_1d(np.asarray(tau, dtype=float))
        s = tau[None, :] + np.arange(self.n_pairs)[:, None]
        return s, (s >= 0.0) & (s < self.contact_ratio)

    def radius_at(self, s, gear: int = 1):
        """Distance of the contact point from the centre of gear 1 or 2 [m]."""
        if gear == 1:
            return np.hypot(self.rb1_m, self.r1_at(s))
        return np.hypot(self.rb2_m, self.r2_at(s))

    def kinematic_velocities(self, s, mesh_frequency_hz: float):
        """Nominal surface velocities u1 = R1 w1, u2 = R2 w2, rolling ur, sliding us [m/s] at s."""
        w1 = 2.0 * math.pi * mesh_frequency_hz / self.teeth_pinion
        w2 = w1 * self.teeth_pinion / self.teeth_gear
        u1 = self.r1_at(s) * w1
        u2 = self.r2_at(s) * w2
        return u1, u2, 0.5 * (u1 + u2), u1 - u2


def mesh_geometry(gear: GearPair) -> MeshGeometry:
    """Involute geometry from Table 1 data (checked against DESIGN §1 in tests/test_geometry.py)."""
    z1, z2, m = gear.teeth_pinion, gear.teeth_gear, gear.module_m
    phi = math.radians(gear.pressure_angle_deg)
    rb1, rb2 = 0.5 * m * z1 * math.cos(phi), 0.5 * m * z2 * math.cos(phi)
    ra1, ra2 = 0.5 * gear.outside_diameter_pinion_m, 0.5 * gear.outside_diameter_gear_m
    c = gear.center_distance_m
    phi_op = math.acos((rb1 + rb2) / c)
    loa = c * math.sin(phi_op)
    reach1 = math.sqrt(ra1 ** 2 - rb1 ** 2)   # B1 to the pinion tip contact
    reach2 = math.sqrt(ra2 ** 2 - rb2 ** 2)   # B2 to the gear tip contact (= the SAP of the pinion)
    r1_sap = loa - reach2
    path = reach1 - r1_sap
    pb = 2.0 * math.pi * rb1 / z1
    cr = path / pb
    r1_pitch = rb1 * math.tan(phi_op)
    return MeshGeometry(
        rb1_m=rb1, rb2_m=rb2, ra1_m=ra1, ra2_m=ra2,
        r1_pitch_radius_m=c * z1 / (z1 + z2), r2_pitch_radius_m=c * z2 / (z1 + z2),
        operating_pressure_angle_deg=math.degrees(phi_op), line_of_action_m=loa,
        r1_sap_m=r1_sap, r1_tip_m=reach1, r1_pitch_m=r1_pitch, path_of_contact_m=path,
        base_pitch_m=pb, contact_ratio=cr, roll_angle_pitch_deg=math.degrees(math.tan(phi_op)),
        pitch_position=(r1_pitch - r1_sap) / pb, n_pairs=int(math.ceil(cr - 1e-12)),
        teeth_pinion=z1, teeth_gear=z2)

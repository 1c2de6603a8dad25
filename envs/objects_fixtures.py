"""Metadata for the fixture kinds (static, articulated furniture) under ``envs/assets/objects``.

Fixtures are mocap bodies in a scene (a layout places them); their child bodies carry the joints.
All coordinates are in the fixture's root frame (origin at the bottom centre, front facing -x), except
a drawer region, which lives in its drawer body's frame (``Region.body``) and moves with the drawer.

Cabinet handle bars stand 0.07 off the drawer fronts and the handle sites sit in the middle of that
gap, so the column around a site that the Panda hand (0.06 thick along the drawer axis, its fingers
closing along y) descends through is free of every cabinet geom at any height: a gripper lowered to a
lower drawer's handle passes in front of the drawers above. The bars sit at +y (0.06 <= y), clear of a
bowl (r 0.055) lowered into an open drawer at its region centre. A hand carrying that bowl must keep
to the robot's side or the -y side of the bowl: the hand is 0.2 long along its closing axis and would
meet the carcass (x > -D/2) or the bars (+y) otherwise.
"""

from __future__ import annotations

from envs.objspec import JointSpec, ObjectSpec, Region


def _cabinet(kind: str, rgba, half_extents, top_z: float, top_half_xy, region_pos, region_half) -> ObjectSpec:
    regions = {"top_side": Region(pos=(0.0, 0.0, top_z - 0.005), half_size=(*top_half_xy, 0.005),
                                  contact_geoms=("carcass_top",))}
    joints = {}
    for level in ("top", "middle", "bottom"):
        drawer = f"{level}_drawer"
        regions[f"{level}_region"] = Region(pos=region_pos, half_size=region_half,
                                            contact_geoms=(f"{drawer}_bottom",), body=drawer)
        joints[drawer] = JointSpec(joint=drawer, kind="drawer", handle_site=f"{level}_handle", qpos0=0.0)
    return ObjectSpec(kind=kind, file=f"{kind}.xml", fixture=True, half_extents=half_extents,
                      contact_geoms=("carcass_bottom",), rgba=rgba, grasp=None, regions=regions, joints=joints)


FIXTURES: dict[str, ObjectSpec] = {
    # 0.22 (x) x 0.22 (y) x 0.30 carcass; handle bars reach x = -0.19. Drawer interior 0.16 x 0.174 x 0.06.
    "wooden_cabinet": _cabinet("wooden_cabinet", (0.55, 0.35, 0.18, 1.0), (0.19, 0.11, 0.30), 0.30, (0.10, 0.10),
                               (-0.02, 0.0, 0.044), (0.08, 0.087, 0.03)),
    # 0.24 x 0.24 x 0.31 carcass; handle bars reach x = -0.20. Drawer interior 0.16 x 0.194 x 0.06.
    "white_cabinet": _cabinet("white_cabinet", (0.93, 0.93, 0.91, 1.0), (0.20, 0.12, 0.31), 0.31, (0.11, 0.11),
                              (-0.03, 0.0, 0.044), (0.08, 0.097, 0.03)),
    "flat_stove": ObjectSpec(
        kind="flat_stove", file="flat_stove.xml", fixture=True, half_extents=(0.10, 0.125, 0.072),
        contact_geoms=("stove_top",), rgba=(0.12, 0.12, 0.13, 1.0), grasp=None,
        regions={"cook_region": Region(pos=(0.03, 0.0, 0.035), half_size=(0.06, 0.06, 0.005),
                                       contact_geoms=("stove_top",))},
        joints={"knob": JointSpec(joint="knob", kind="knob", handle_site="knob_fin", qpos0=0.0)}),
    "wine_rack": ObjectSpec(
        kind="wine_rack", file="wine_rack.xml", fixture=True, half_extents=(0.10, 0.10, 0.12),
        contact_geoms=("rack_left", "rack_right", "rack_bottom"), rgba=(0.45, 0.27, 0.13, 1.0), grasp=None,
        regions={"top_region": Region(pos=(0.0, 0.0, 0.115), half_size=(0.09, 0.09, 0.005),
                                      contact_geoms=("rack_top",))}),
    "basket": ObjectSpec(
        kind="basket", file="basket.xml", fixture=True, half_extents=(0.12, 0.10, 0.07),
        contact_geoms=("basket_floor",), rgba=(0.72, 0.55, 0.30, 1.0), grasp=None,
        regions={"contain_region": Region(pos=(0.0, 0.0, 0.04), half_size=(0.112, 0.092, 0.03),
                                          contact_geoms=("basket_floor",))}),
    "desk_caddy": ObjectSpec(
        kind="desk_caddy", file="desk_caddy.xml", fixture=True, half_extents=(0.11, 0.125, 0.06),
        contact_geoms=("back_floor", "front_floor"), rgba=(0.22, 0.30, 0.42, 1.0), grasp=None,
        regions={"back_contain_region": Region(pos=(0.053, 0.0, 0.034), half_size=(0.049, 0.117, 0.026),
                                               contact_geoms=("back_floor",)),
                 "front_contain_region": Region(pos=(-0.053, 0.0, 0.034), half_size=(0.049, 0.117, 0.026),
                                                contact_geoms=("front_floor",))}),
    # The door (hinge at its +y edge, x = -0.13) opens toward -x with negative qpos; tasks start it at -1.6.
    "microwave": ObjectSpec(
        kind="microwave", file="microwave.xml", fixture=True, half_extents=(0.15, 0.20, 0.28),
        contact_geoms=("cavity_floor", "control_block"), rgba=(0.82, 0.82, 0.84, 1.0), grasp=None,
        regions={"heating_region": Region(pos=(0.005, 0.045, 0.145), half_size=(0.135, 0.145, 0.115),
                                          contact_geoms=("cavity_floor",))},
        joints={"door": JointSpec(joint="door", kind="door", handle_site="door_edge", qpos0=0.0)}),
}

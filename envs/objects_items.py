"""Movable object kinds (tableware, kitchen items, groceries, mugs, a book) and their metadata.

One MJCF file per kind under ``envs/assets/objects``; see ``envs.objspec`` for the conventions.
Round things collide as boxes (MJX-JAX has no cylinder-box pair) and are drawn with visual
cylinders; bowl-like containers are a base box plus an octagon of 8 wall boxes. Grasps are
top-down, in the object frame; ``width`` is the collision extent across the closing axis.
"""

from __future__ import annotations

import math

from envs.objspec import Grasp, ObjectSpec, Region


def _item(kind, half_extents, contact_geoms, rgba, grasp, mass, regions=None) -> ObjectSpec:
    return ObjectSpec(kind=kind, file=f"{kind}.xml", fixture=False, half_extents=half_extents,
                      contact_geoms=contact_geoms, rgba=rgba, grasp=grasp, regions=regions or {}, mass=mass)


_ITEMS = [
    _item("akita_black_bowl", (0.055, 0.055, 0.045), ('base',), (0.07, 0.07, 0.08, 1),
          Grasp(pos=(-0.05, 0.0, 0.033), yaw=0.0, width=0.01), mass=0.1,
          regions={"contain_region": Region(pos=(0.0, 0.0, 0.026), half_size=(0.04, 0.04, 0.018), contact_geoms=('base',))}),
    _item("plate", (0.09, 0.09, 0.016), ('base',), (0.95, 0.93, 0.86, 1),
          Grasp(pos=(0.085, 0.0, 0.011), yaw=0.0, width=0.01), mass=0.15,
          regions={"top_region": Region(pos=(0.0, 0.0, 0.003), half_size=(0.07, 0.07, 0.003), contact_geoms=('base',))}),
    _item("ramekin", (0.04, 0.04, 0.04), ('base',), (0.78, 0.42, 0.26, 1),
          Grasp(pos=(0.036, 0.0, 0.028), yaw=0.0, width=0.008), mass=0.08,
          regions={"contain_region": Region(pos=(0.0, 0.0, 0.022), half_size=(0.028, 0.028, 0.016), contact_geoms=('base',))}),
    _item("cookie_box", (0.045, 0.03, 0.035), ('box',), (0.85, 0.62, 0.3, 1),
          Grasp(pos=(0.0, 0.0, 0.0175), yaw=math.pi / 2, width=0.06), mass=0.1),
    _item("frypan", (0.19, 0.075, 0.032), ('base',), (0.16, 0.16, 0.17, 1),
          Grasp(pos=(0.15, 0.0, 0.025), yaw=math.pi / 2, width=0.022), mass=0.25,
          regions={"top_region": Region(pos=(0.0, 0.0, 0.004), half_size=(0.05, 0.05, 0.004), contact_geoms=('base',))}),
    _item("moka_pot", (0.03, 0.054, 0.105), ('body',), (0.72, 0.73, 0.76, 1),
          Grasp(pos=(0.0, 0.0, 0.065), yaw=0.0, width=0.06), mass=0.15),
    _item("wine_bottle", (0.03, 0.03, 0.22), ('body',), (0.08, 0.28, 0.12, 1),
          Grasp(pos=(0.0, 0.0, 0.09), yaw=0.0, width=0.06), mass=0.3),
    _item("cream_cheese", (0.035, 0.025, 0.03), ('box',), (0.78, 0.8, 0.84, 1),
          Grasp(pos=(0.0, 0.0, 0.015), yaw=math.pi / 2, width=0.05), mass=0.06),
    _item("alphabet_soup", (0.03, 0.03, 0.095), ('body',), (0.78, 0.1, 0.12, 1),
          Grasp(pos=(0.0, 0.0, 0.0475), yaw=0.0, width=0.06), mass=0.15),
    _item("tomato_sauce", (0.031, 0.031, 0.082), ('body',), (0.9, 0.32, 0.08, 1),
          Grasp(pos=(0.0, 0.0, 0.041), yaw=0.0, width=0.062), mass=0.14),
    _item("ketchup", (0.0275, 0.0275, 0.14), ('body',), (0.82, 0.06, 0.05, 1),
          Grasp(pos=(0.0, 0.0, 0.06), yaw=0.0, width=0.055), mass=0.2),
    _item("bbq_sauce", (0.0275, 0.0275, 0.13), ('body',), (0.33, 0.15, 0.06, 1),
          Grasp(pos=(0.0, 0.0, 0.06), yaw=0.0, width=0.055), mass=0.2),
    _item("salad_dressing", (0.025, 0.025, 0.15), ('body',), (0.93, 0.86, 0.55, 1),
          Grasp(pos=(0.0, 0.0, 0.06), yaw=0.0, width=0.05), mass=0.18),
    _item("butter", (0.04, 0.02, 0.03), ('box',), (0.98, 0.87, 0.35, 1),
          Grasp(pos=(0.0, 0.0, 0.015), yaw=math.pi / 2, width=0.04), mass=0.1),
    _item("milk", (0.0275, 0.0275, 0.135), ('body',), (0.96, 0.96, 0.96, 1),
          Grasp(pos=(0.0, 0.0, 0.06), yaw=math.pi / 2, width=0.055), mass=0.13),
    _item("orange_juice", (0.029, 0.029, 0.142), ('body',), (0.98, 0.55, 0.05, 1),
          Grasp(pos=(0.0, 0.0, 0.065), yaw=0.0, width=0.058), mass=0.135),
    _item("chocolate_pudding", (0.03, 0.025, 0.04), ('box',), (0.36, 0.2, 0.1, 1),
          Grasp(pos=(0.0, 0.0, 0.02), yaw=math.pi / 2, width=0.05), mass=0.08),
    _item("white_mug", (0.03, 0.054, 0.08), ('body',), (0.97, 0.97, 0.97, 1),
          Grasp(pos=(0.0, 0.0, 0.04), yaw=0.0, width=0.06), mass=0.16),
    _item("yellow_white_mug", (0.029, 0.053, 0.085), ('body',), (0.98, 0.82, 0.15, 1),
          Grasp(pos=(0.0, 0.0, 0.0425), yaw=0.0, width=0.058), mass=0.16),
    _item("red_mug", (0.032, 0.056, 0.075), ('body',), (0.8, 0.08, 0.08, 1),
          Grasp(pos=(0.0, 0.0, 0.0375), yaw=0.0, width=0.064), mass=0.16),
    _item("book", (0.055, 0.0325, 0.025), ('book',), (0.15, 0.3, 0.62, 1),
          Grasp(pos=(0.0, 0.0, 0.0125), yaw=math.pi / 2, width=0.065), mass=0.12),
]

ITEMS: dict[str, ObjectSpec] = {spec.kind: spec for spec in _ITEMS}

"""The registry of object and fixture kinds: ``get(kind) -> ObjectSpec``.

Movable kinds are in ``objects_items.py``, fixtures in ``objects_fixtures.py``; each spec names
its MJCF file under ``envs/assets/objects``.
"""

from __future__ import annotations

from envs.objects_fixtures import FIXTURES
from envs.objects_items import ITEMS
from envs.objspec import ObjectSpec

OBJECTS: dict[str, ObjectSpec] = {**ITEMS, **FIXTURES}


def get(kind: str) -> ObjectSpec:
    try:
        return OBJECTS[kind]
    except KeyError:
        raise KeyError(f"unknown object kind {kind!r}; known kinds: {sorted(OBJECTS)}") from None

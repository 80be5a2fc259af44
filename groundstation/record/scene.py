"""One step of a mission as Foxglove 3D scenes: robots, their cells and disks, the region.

Each computed step (:class:`groundstation.record.monitor.Row`) becomes one ``foxglove.SceneUpdate``
per topic of :data:`SCENE_TOPICS`, built with foxglove-sdk's message types and encoded by it
(protobuf, with its ``foxglove.SceneUpdate`` schema: the records foxglove-sdk's own MCAP
writer and WebSocket server produce), so the recorder and the live server send the same bytes.

Frame :data:`FRAME`: the mission plane in metres, x east, y north (normalised units times the
mission's ``scale_m``; ``agent.core.units``), z up.  What is drawn:

* ``/scene/region``: the true region of the step (the pose the metrics use), a line loop;
* ``/scene/robots``: one entity per live robot (id ``robot/<i>``): a sphere at its true
  position and its id as a label; dead robots disappear (each update first deletes all);
* ``/scene/cells``: the cell each robot computed in Alg. 1 (``polygon ∩ disk(r/2)``, the arc
  drawn as a polyline), line loops;
* ``/scene/disks``: the disk of radius r/2 around each robot (what coverage by disks counts),
  flat translucent cylinders;
* ``/scene/links``: the communication graph of the step, one segment per pair of live robots
  of which one heard the other (the relay's delivery graph: the messages in their rx batches).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import shapely
from foxglove.messages import (
    Color,
    CylinderPrimitive,
    KeyValuePair,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from agent.core.cell import Cell

FRAME = "mission"
REGION, ROBOTS, CELLS, DISKS = "/scene/region", "/scene/robots", "/scene/cells", "/scene/disks"
LINKS = "/scene/links"
SCENE_TOPICS = (REGION, ROBOTS, CELLS, DISKS, LINKS)
SCHEMA = SceneUpdate.get_schema()  #: foxglove-sdk's (name ``foxglove.SceneUpdate``, protobuf)
ARC_SEGMENTS = 16  #: segments per quarter circle of a cell's arc

_BLUE = Color(r=0.12, g=0.25, b=0.84, a=1.0)
_DISK = Color(r=0.12, g=0.25, b=0.84, a=0.12)
_CELL = Color(r=0.2, g=0.2, b=0.2, a=0.8)
_REGION = Color(r=0.0, g=0.0, b=0.0, a=1.0)
_WHITE = Color(r=1.0, g=1.0, b=1.0, a=1.0)
_LINK = Color(r=0.5, g=0.5, b=0.5, a=0.6)


def _pose(x: float, y: float, z: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z))


def _loop(points: np.ndarray, scale_m: float, color: Color, thickness: float) -> LinePrimitive:
    return LinePrimitive(
        type=LinePrimitiveLineType.LineLoop,
        pose=_pose(0.0, 0.0),
        thickness=thickness,
        scale_invariant=True,
        points=[Point3(x=float(x) * scale_m, y=float(y) * scale_m) for x, y in points],
        color=color,
    )


def cell_outline(cell: Cell) -> np.ndarray:
    """The boundary of ``polygon(vertices) ∩ disk(center, radius)`` (arcs as polylines);
    empty for an empty cell."""
    if len(cell.vertices) < 3 or cell.area <= 0.0:
        return np.empty((0, 2))
    disk = shapely.Point(cell.center).buffer(cell.radius, quad_segs=ARC_SEGMENTS)
    shape = shapely.Polygon(cell.vertices).intersection(disk)
    if shape.is_empty or shape.geom_type != "Polygon":
        return np.empty((0, 2))
    return np.asarray(shape.exterior.coords)[:-1]


def scene_updates(
    stamp_ns: int,
    step: int,
    robots: Sequence[int],
    positions: np.ndarray,
    cells: Sequence[Cell],
    region: np.ndarray,
    r: float,
    scale_m: float,
    heard: Iterable[tuple[int, int]] = (),
) -> dict[str, SceneUpdate]:
    """Step ``step``'s scenes, by topic, stamped ``stamp_ns``.  ``positions[j]`` is robot
    ``robots[j]``'s true position and ``cells[j]`` its cell (normalised units); ``region`` the
    true region's vertices; ``heard``: (receiver, sender) pairs of the step's deliveries."""
    ts = Timestamp(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
    clear = [SceneEntityDeletion(timestamp=ts, type=SceneEntityDeletionType.All)]

    def entity(eid: str, **primitives: object) -> SceneEntity:
        return SceneEntity(timestamp=ts, frame_id=FRAME, id=eid, **primitives)  # type: ignore[arg-type]

    at = {
        i: (float(x) * scale_m, float(y) * scale_m)
        for i, (x, y) in zip(robots, positions, strict=True)
    }
    dot = 0.1 * r * scale_m  #: the sphere's diameter
    robot_entities = [
        SceneEntity(
            timestamp=ts,
            frame_id=FRAME,
            id=f"robot/{i}",
            metadata=[
                KeyValuePair(key="robot", value=str(i)),
                KeyValuePair(key="step", value=str(step)),
            ],
            spheres=[
                SpherePrimitive(pose=_pose(x, y), size=Vector3(x=dot, y=dot, z=dot), color=_BLUE)
            ],
            texts=[
                TextPrimitive(
                    pose=_pose(x, y, dot),
                    billboard=True,
                    font_size=14.0,
                    scale_invariant=True,
                    color=_WHITE,
                    text=str(i),
                )
            ],
        )
        for i, (x, y) in at.items()
    ]
    disks = [
        CylinderPrimitive(
            pose=_pose(x, y),
            size=Vector3(x=r * scale_m, y=r * scale_m, z=0.001 * r * scale_m),
            bottom_scale=1.0,
            top_scale=1.0,
            color=_DISK,
        )
        for x, y in at.values()
    ]
    pairs = sorted({(min(a, b), max(a, b)) for a, b in heard if a in at and b in at and a != b})
    links = LinePrimitive(
        type=LinePrimitiveLineType.LineList,
        pose=_pose(0.0, 0.0),
        thickness=1.0,
        scale_invariant=True,
        points=[Point3(x=at[i][0], y=at[i][1]) for pair in pairs for i in pair],
        color=_LINK,
    )
    outlines = [cell_outline(c) for c in cells]
    cell_lines = [_loop(o, scale_m, _CELL, 1.0) for o in outlines if len(o)]
    return {
        REGION: SceneUpdate(
            deletions=clear,
            entities=[entity("region", lines=[_loop(region, scale_m, _REGION, 2.5)])],
        ),
        ROBOTS: SceneUpdate(deletions=clear, entities=robot_entities),
        CELLS: SceneUpdate(deletions=clear, entities=[entity("cells", lines=cell_lines)]),
        DISKS: SceneUpdate(deletions=clear, entities=[entity("disks", cylinders=disks)]),
        LINKS: SceneUpdate(deletions=clear, entities=[entity("links", lines=[links])]),
    }

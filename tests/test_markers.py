"""The simulator's MarkerArray: built once, updated in place, always the world's current state."""
import math

import numpy as np
import pytest

pytest.importorskip("visualization_msgs.msg")

from jam_sim.markers import BEAM_LENGTH, SECTOR_TRIANGLES, WorldMarkers  # noqa: E402
from jam_sim.world import BatchedWorld  # noqa: E402


def _far_corner_angles(sector, pos):
    return [math.atan2(p.y - pos[1], p.x - pos[0]) for p in sector.points[1::3]]


def test_markers_follow_the_world_and_a_kept_array_equals_a_fresh_one(cfg):
    world = BatchedWorld(cfg, 1)
    world.reset([3])
    kept = WorldMarkers(cfg, world)
    for t in range(25):
        world.step(np.array([[0.05, -0.08]]))
        array = kept.update(1000 * t)
    fresh = WorldMarkers(cfg, world).update(1000 * 24)
    assert array == fresh  # rosidl messages compare field by field
    g = world.geometry
    by_ns = {(m.ns, m.id): m for m in array.markers}
    for w, (pos, ang) in enumerate(zip(g.positions, g.beam_world_angle(world.beams[0]))):
        sector = by_ns[("beams", w)]
        assert len(sector.points) == 3 * SECTOR_TRIANGLES
        first = _far_corner_angles(sector, pos)[0]
        assert math.isclose(math.remainder(first - (ang - cfg.beam.half_width), 2 * math.pi), 0.0, abs_tol=1e-9)
        assert math.isclose(math.dist((sector.points[1].x, sector.points[1].y), pos), BEAM_LENGTH)
    for i, (x, y) in enumerate(world.pos[0]):
        adv = by_ns[("adversaries", i)]
        assert (adv.pose.position.x, adv.pose.position.y) == (x, y)
    assert all(m.header.stamp.nanosec == 24000 and m.header.frame_id == "world" for m in array.markers)

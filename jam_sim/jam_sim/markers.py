"""A MarkerArray of the world (frame "world") for Foxglove or RViz: beams, adversaries, jammers."""
from __future__ import annotations

import math

from .config import ScenarioConfig
from .world import BatchedWorld

BEAM_LENGTH = 150.0  # long enough to cross the 100 x 100 region
SECTOR_TRIANGLES = 8  # a beam is drawn as a fan of this many triangles


class WorldMarkers:
    """Builds the MarkerArray once and, at each update, moves what moves (beam sectors, adversaries)
    in place: rosidl message objects are slow to create, and the simulator sends one every few steps."""

    def __init__(self, cfg: ScenarioConfig, world: BatchedWorld):
        from geometry_msgs.msg import Point
        from visualization_msgs.msg import Marker, MarkerArray

        def marker(ns: str, mid: int, mtype: int, rgba, scale: float) -> Marker:
            m = Marker()
            m.header.frame_id = "world"
            m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
            m.pose.orientation.w = 1.0
            m.color.r, m.color.g, m.color.b, m.color.a = rgba
            m.scale.x = m.scale.y = m.scale.z = scale
            return m

        self.cfg, self.world = cfg, world
        self.array = MarkerArray()
        self.sectors = []
        for w, pos in enumerate(world.geometry.positions):
            sector = marker("beams", w, Marker.TRIANGLE_LIST, (1.0, 0.6, 0.0, 0.35), 1.0)
            sector.points = [Point(x=float(pos[0]), y=float(pos[1])) for _ in range(3 * SECTOR_TRIANGLES)]
            jam = marker("jammers", w, Marker.CUBE, (0.1, 0.4, 1.0, 1.0), 3.0)
            jam.pose.position.x, jam.pose.position.y = float(pos[0]), float(pos[1])
            self.sectors.append(sector)
            self.array.markers += [sector, jam]
        self.adversaries = [marker("adversaries", i, Marker.SPHERE,
                                   (1.0, 0.1, 0.1, 1.0) if i == 0 else (1.0, 0.5, 0.5, 1.0), 2.5)
                            for i in range(cfg.num_adversaries)]
        self.array.markers += self.adversaries

    def update(self, stamp_ns: int):
        """The MarkerArray for the world's current state (environment 0), stamped ``stamp_ns``."""
        from jam_contract.codecs import ns_to_stamp

        stamp = ns_to_stamp(stamp_ns)
        g, hw = self.world.geometry, self.cfg.beam.half_width
        for sector, pos, ang in zip(self.sectors, g.positions, g.beam_world_angle(self.world.beams[0])):
            x, y = float(pos[0]), float(pos[1])
            for k in range(SECTOR_TRIANGLES):  # the apex stays at the jammer; the two far corners move
                a0 = ang - hw + 2 * hw * k / SECTOR_TRIANGLES
                a1 = ang - hw + 2 * hw * (k + 1) / SECTOR_TRIANGLES
                p0, p1 = sector.points[3 * k + 1], sector.points[3 * k + 2]
                p0.x, p0.y = float(x + BEAM_LENGTH * math.cos(a0)), float(y + BEAM_LENGTH * math.sin(a0))
                p1.x, p1.y = float(x + BEAM_LENGTH * math.cos(a1)), float(y + BEAM_LENGTH * math.sin(a1))
        for adv, (x, y) in zip(self.adversaries, self.world.pos[0]):
            adv.pose.position.x, adv.pose.position.y = float(x), float(y)
        for m in self.array.markers:
            m.header.stamp = stamp
        return self.array


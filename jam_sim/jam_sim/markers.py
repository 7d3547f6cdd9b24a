"""A MarkerArray of the world (frame "world") for Foxglove or RViz: beams, adversaries, jammers."""
from __future__ import annotations

import math

from .config import ScenarioConfig
from .world import BatchedWorld

BEAM_LENGTH = 150.0  # long enough to cross the 100 x 100 region


def world_markers(cfg: ScenarioConfig, world: BatchedWorld, stamp_ns: int):
    from jam_contract.codecs import ns_to_stamp
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    stamp = ns_to_stamp(stamp_ns)
    out = MarkerArray()

    def marker(ns: str, mid: int, mtype: int, rgba) -> Marker:
        m = Marker()
        m.header.frame_id = "world"
        m.header.stamp = stamp
        m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
        m.pose.orientation.w = 1.0
        m.color.r, m.color.g, m.color.b, m.color.a = rgba
        return m

    g = world.geometry
    hw = cfg.beam.half_width
    beams_world = g.beam_world_angle(world.beams[0])
    for w, (pos, ang) in enumerate(zip(g.positions, beams_world)):
        sector = marker("beams", w, Marker.TRIANGLE_LIST, (1.0, 0.6, 0.0, 0.35))
        sector.scale.x = sector.scale.y = sector.scale.z = 1.0
        n = 8
        for k in range(n):
            a0 = ang - hw + 2 * hw * k / n
            a1 = ang - hw + 2 * hw * (k + 1) / n
            sector.points += [Point(x=float(pos[0]), y=float(pos[1])),
                              Point(x=float(pos[0] + BEAM_LENGTH * math.cos(a0)), y=float(pos[1] + BEAM_LENGTH * math.sin(a0))),
                              Point(x=float(pos[0] + BEAM_LENGTH * math.cos(a1)), y=float(pos[1] + BEAM_LENGTH * math.sin(a1)))]
        out.markers.append(sector)
        jam = marker("jammers", w, Marker.CUBE, (0.1, 0.4, 1.0, 1.0))
        jam.pose.position.x, jam.pose.position.y = float(pos[0]), float(pos[1])
        jam.scale.x = jam.scale.y = jam.scale.z = 3.0
        out.markers.append(jam)
    for i, (x, y) in enumerate(world.pos[0]):
        adv = marker("adversaries", i, Marker.SPHERE, (1.0, 0.1, 0.1, 1.0) if i == 0 else (1.0, 0.5, 0.5, 1.0))
        adv.pose.position.x, adv.pose.position.y = float(x), float(y)
        adv.scale.x = adv.scale.y = adv.scale.z = 2.5
        out.markers.append(adv)
    return out

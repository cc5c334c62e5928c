"""``render_mode="rgb_array"``: the intersection drawn with highway-env's road and vehicle graphics.

highway-env (the optional ``render`` extra: ``pip install 'probecount[render]'``) and pygame
are imported here, lazily, when the first frame is drawn; nothing else in the package
needs them. Lanes come from the SUMO network's lane shapes (sumolib), vehicles from SUMO
at render time (positions and angles of the vehicles on the approaches, the exit edges
and inside the junction: per-vehicle getters, fine for rendering, never used in
training steps). Probes are drawn in :data:`PROBE_COLOR`, other vehicles in
:data:`VEHICLE_COLOR`, each controlled link has a signal head at its stop bar in the
colour of its current state, and beside each approach its estimated count and its true
count are written in :data:`LABEL_COLOR` (``est 12.3 / true 14``), so that a researcher can
watch the estimator work.
"""

from __future__ import annotations

import math
import os
from typing import Any, Callable

import numpy as np

from envs.layout import IntersectionLayout

PROBE_COLOR = (255, 110, 0)  # orange
VEHICLE_COLOR = (60, 140, 255)  # blue
SIGNAL_COLORS = {"G": (0, 220, 0), "g": (0, 150, 0), "y": (255, 220, 0), "Y": (255, 220, 0),
                 "r": (230, 0, 0), "R": (230, 0, 0), "s": (160, 0, 160), "u": (255, 150, 0)}
OFF_COLOR = (90, 90, 90)
LABEL_COLOR = (235, 235, 255)
LABEL_BACK_M = 40.0  # a label sits this far upstream of its approach's stop bar, beside the road
BACKGROUND = (100, 100, 100)


class IntersectionRenderer:
    """Draws frames of one intersection.

    :param layout: the intersection.
    :param net_file: the SUMO network (lane shapes, junction shape).
    :param size: frame width and height in pixels.
    :param view_m: side of the square area shown, centred on the junction (m).
    """

    def __init__(self, layout: IntersectionLayout, net_file: str, size: int = 600, view_m: float = 200.0,
                 units: list[tuple[int, str]] | None = None) -> None:
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        try:
            import pygame
            from highway_env.road.graphics import RoadGraphics, WorldSurface
            from highway_env.road.lane import LineType, StraightLane
            from highway_env.road.road import Road, RoadNetwork
            from highway_env.vehicle.graphics import VehicleGraphics
            from highway_env.vehicle.kinematics import Vehicle
        except ImportError as exc:
            raise ImportError("render_mode='rgb_array' needs highway-env: pip install 'probecount[render]' "
                              f"(or pip install highway-env); {exc}") from None
        import sumolib

        self._pygame = pygame
        self._RoadGraphics, self._VehicleGraphics, self._Vehicle = RoadGraphics, VehicleGraphics, Vehicle
        self.layout = layout
        self.size = int(size)
        net = sumolib.net.readNet(net_file, withInternal=True)
        first_lane = net.getLane(layout.approaches[0].lanes[0])
        node = first_lane.getEdge().getToNode()
        cx, cy = node.getCoord()
        self.center = (cx, cy)
        self.junction_shape = [self._world(x, y) for x, y in node.getShape()]
        network = RoadNetwork()
        edges = [a.edge for a in layout.approaches] + list(layout.out_edges)
        self.edges = edges
        self.internal_lanes: list[str] = []
        for eid in edges:
            for lane in net.getEdge(eid).getLanes():
                shape = lane.getShape()
                for k, ((x0, y0), (x1, y1)) in enumerate(zip(shape[:-1], shape[1:])):
                    start, end = np.array(self._world(x0, y0)), np.array(self._world(x1, y1))
                    if np.linalg.norm(end - start) < 0.1:
                        continue
                    network.add_lane(f"{eid}:{k}", f"{eid}:{k + 1}", StraightLane(
                        start, end, width=lane.getWidth(), line_types=(LineType.CONTINUOUS, LineType.CONTINUOUS)))
            for lane in net.getEdge(eid).getLanes():
                for conn in lane.getOutgoing():
                    via = conn.getViaLaneID()
                    if via and via not in self.internal_lanes:
                        self.internal_lanes.append(via)
        self.road = Road(network=network)
        # signal heads: at the end of each link's incoming lane, spread across the lane
        heads = []
        per_lane: dict[str, int] = {}
        for link in layout.links:
            lane = net.getLane(link.in_lane)
            (x0, y0), (x1, y1) = lane.getShape()[-2], lane.getShape()[-1]
            d = math.hypot(x1 - x0, y1 - y0) or 1.0
            ux, uy = (x1 - x0) / d, (y1 - y0) / d
            k = per_lane.get(link.in_lane, 0)
            per_lane[link.in_lane] = k + 1
            back = 1.0 + 1.6 * k
            heads.append((link.index, self._world(x1 - ux * back, y1 - uy * back)))
        self.heads = heads
        # count labels: upstream of each approach's stop bar, off the road's right edge; one per unit
        # (lane group or approach), an approach's units one after the other upstream
        if units is None:
            units = [(i, "") for i in range(len(layout.approaches))]
        labels = []
        for a, prefix in units:
            ap = layout.approaches[a]
            lanes = [net.getLane(ln) for ln in ap.lanes]
            (x0, y0), (x1, y1) = lanes[0].getShape()[-2], lanes[0].getShape()[-1]
            d = math.hypot(x1 - x0, y1 - y0) or 1.0
            ux, uy = (x1 - x0) / d, (y1 - y0) / d
            back = min(LABEL_BACK_M, 0.8 * ap.length)
            side = 0.5 * sum(ln.getWidth() for ln in lanes) + 2.0  # the right-hand edge of the road, and a gap
            anchor = self._world(x1 - ux * back + uy * side, y1 - uy * back - ux * side)
            labels.append((anchor, (uy, ux), prefix, a))  # the right-hand normal, in the frame's coordinates (y down)
        self.labels = labels
        pygame.font.init()
        self.font = pygame.font.Font(None, max(12, self.size // 40))
        self.surface = WorldSurface((self.size, self.size), 0, pygame.Surface((self.size, self.size)))
        self.surface.scaling = self.size / float(view_m)
        self.surface.origin = np.array([-view_m / 2.0, -view_m / 2.0])

    def _world(self, x: float, y: float) -> tuple[float, float]:
        """SUMO coordinates (y up) to the frame's, centred on the junction (y down)."""
        return x - self.center[0], -(y - self.center[1])

    def _heading(self, angle_deg: float) -> float:
        """SUMO angle (degrees, 0 north, clockwise) to highway-env heading (radians, y down)."""
        a = math.radians(angle_deg)
        return math.atan2(-math.cos(a), math.sin(a))

    def frame(self, api: Any, is_probe: Callable[[str], bool],
              counts: list[tuple[float, float]] | None = None) -> np.ndarray:
        """One HxWx3 uint8 frame of the current simulation state.

        :param api: the libsumo module or TraCI connection.
        :param is_probe: tells whether a vehicle id is a probe.
        :param counts: per unit (as given to the constructor), its estimated and true count, written beside it.
        """
        pygame = self._pygame
        surf = self.surface
        surf.fill(BACKGROUND)
        self._RoadGraphics.display(self.road, surf)
        if len(self.junction_shape) >= 3:
            pygame.draw.polygon(surf, (80, 80, 80), [surf.pos2pix(x, y) for x, y in self.junction_shape])
        ids: list[str] = []
        for eid in self.edges:
            ids.extend(api.edge.getLastStepVehicleIDs(eid))
        for lane in self.internal_lanes:
            ids.extend(api.lane.getLastStepVehicleIDs(lane))
        for vid in dict.fromkeys(ids):
            x, y = api.vehicle.getPosition(vid)
            angle = api.vehicle.getAngle(vid)
            length = api.vehicle.getLength(vid)
            # SUMO's position is the front bumper; highway-env's the centre
            a = math.radians(angle)
            cx, cy = x - math.sin(a) * length / 2, y - math.cos(a) * length / 2
            v = self._Vehicle(self.road, np.array(self._world(cx, cy)), self._heading(angle), 0.0)
            v.LENGTH = length
            v.WIDTH = api.vehicle.getWidth(vid)
            v.color = PROBE_COLOR if is_probe(vid) else VEHICLE_COLOR
            self._VehicleGraphics.display(v, surf, offscreen=True)
        state = api.trafficlight.getRedYellowGreenState(self.layout.tls_id)
        radius = max(2, int(0.9 * surf.scaling))
        for index, (x, y) in self.heads:
            color = SIGNAL_COLORS.get(state[index], OFF_COLOR) if index < len(state) else OFF_COLOR
            pygame.draw.circle(surf, color, surf.pos2pix(x, y), radius)
        away: dict[int, float] = {}  # pixels already taken away from the road, per approach
        for ((x, y), (nx, ny), prefix, a), (est, true) in zip(self.labels, counts or ()):
            text = self.font.render(f"{prefix}est {est:.1f} / true {true:.0f}", True, LABEL_COLOR)
            w, h = text.get_width(), text.get_height()
            px, py = surf.pos2pix(x, y)
            gap = away.get(a, 0.0)
            away[a] = gap + abs(nx) * w + abs(ny) * h + 2.0  # the next label of the approach goes beyond this one
            # the text's side nearest the road touches the anchor (or the approach's previous label)
            cx, cy = px + nx * (w / 2 + gap), py + ny * (h / 2 + gap)
            surf.blit(text, (int(cx - w / 2), int(cy - h / 2)))
        frame = pygame.surfarray.array3d(surf)  # (W, H, 3)
        return np.ascontiguousarray(np.transpose(frame, (1, 0, 2)), dtype=np.uint8)

    def close(self) -> None:
        """Release the drawing surface."""
        self.surface = None

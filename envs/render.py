"""The env's pictures: ``render_mode="rgb_array"`` frames drawn with highway-env's road and vehicle graphics (the
window of ``render_mode="human"`` that shows them is :mod:`envs.window`).

highway-env (the optional ``render`` extra: ``pip install 'probecount[render]'``) and pygame are imported here,
lazily, when the first frame is drawn; nothing else in the package needs them, and importing this module opens
nothing and reads no environment variable. Lanes come from the SUMO network's lane shapes (sumolib), vehicles from
SUMO at render time (positions and angles of the vehicles on the approaches, the exit edges and inside the
junction: per-vehicle getters, fine for rendering, never used in training steps; a frame only reads SUMO, so it
changes no observation, reward or info).

A frame is the map (the ``view_m`` around the junction) above a panel. On the map: probes in :data:`PROBE_COLOR`,
other vehicles in :data:`VEHICLE_COLOR`; a signal head per controlled link at its stop bar in the colour of its
state (:data:`SIGNAL_COLORS`); beside each approach a box with each observed unit's estimated and true count
(``R+T: est 12.3 / true 14``), placed once so that no two boxes overlap and every box is inside the map; and where
halted vehicles of an approach stand beyond the map's edge, a mark at that edge in :data:`QUEUE_COLOR` with their
number (``+7``). The panel has the clock, the signal's current green (or its yellow or all-red and the green that
follows) and the legend.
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
LABEL_BOX_COLOR = (35, 35, 45)
QUEUE_COLOR = (255, 60, 200)  # magenta: halted vehicles beyond the map's edge
PANEL_COLOR = (25, 25, 30)
PANEL_TEXT_COLOR = (230, 230, 230)
HEAD_OUTLINE = (0, 0, 0)
LABEL_BACK_M = 40.0  # a label box sits this far upstream of its approach's stop bar, beside the road
BACKGROUND = (100, 100, 100)
HALTING_MPS = 0.1  # SUMO's halting speed
PANEL_LINES = 3
LABEL_TEMPLATE = "est 888.8 / true 888"  # the widest count text a box is sized for (its layout never moves)
SHORT = {"right": "R", "through": "T", "left": "L", "uturn": "U"}
MOVEMENT_ORDER = ("right", "through", "left", "uturn")


def unit_labels(units: Any) -> list[tuple[int, str]]:
    """Each observed unit's approach and the prefix of its label: a lane group named by its movements (``"R+T: "``),
    an approach by nothing.

    :param units: a junction's units (:class:`envs.layout.LaneGroup` or :class:`envs.layout.Approach` each).
    """
    from envs.layout import LaneGroup

    return [(u.approach, "+".join(SHORT[m] for m in u.movements) + ": ") if isinstance(u, LaneGroup) else (i, "")
            for i, u in enumerate(units)]


def _compass(dx: float, dy: float) -> str:
    """The side of the junction a road comes from, from its direction of travel (SUMO coordinates, y up)."""
    angle = math.degrees(math.atan2(-dy, -dx))  # towards where it comes from
    return ("E", "N", "W", "S")[int(((angle + 45.0) % 360.0) // 90.0)]


class IntersectionRenderer:
    """Draws frames of one intersection.

    :param layout: the intersection.
    :param net_file: the SUMO network (lane shapes, junction shape).
    :param size: the map's width and height in pixels (the frame adds the panel below it).
    :param view_m: side of the square area shown, centred on the junction (m).
    :param units: per observed unit, its approach and the prefix of its label (``"R+T: "``); default one per
        approach.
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
        self.view_m = float(view_m)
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
        pygame.font.init()
        self.font = pygame.font.Font(None, max(14, self.size // 38))
        self.panel_font = pygame.font.Font(None, max(15, self.size // 34))
        self.line_px = self.panel_font.get_linesize()
        self.panel_px = PANEL_LINES * self.line_px + 8
        self.surface = WorldSurface((self.size, self.size), 0, pygame.Surface((self.size, self.size)))
        self.surface.scaling = self.size / self.view_m
        self.surface.origin = np.array([-self.view_m / 2.0, -self.view_m / 2.0])
        self.frame_surface = pygame.Surface((self.size, self.size + self.panel_px))
        scaling = self.surface.scaling
        # each approach: its direction of travel at the stop bar, the side it comes from
        self.sides: list[str] = []
        ends = []
        for ap in layout.approaches:
            (x0, y0), (x1, y1) = net.getLane(ap.lanes[0]).getShape()[-2:]
            d = math.hypot(x1 - x0, y1 - y0) or 1.0
            ends.append(((x1, y1), ((x1 - x0) / d, (y1 - y0) / d)))
            self.sides.append(_compass(x1 - x0, y1 - y0))
        # signal heads: at the end of each link's incoming lane, one after the other upstream, each a disc about
        # half a lane wide (at least 5 px in radius) with a dark outline
        widths = [net.getLane(link.in_lane).getWidth() for link in layout.links] or [3.2]
        self.head_radius = max(5, int(round(0.45 * min(widths) * scaling)))
        spacing_m = (2 * self.head_radius + 2) / scaling
        heads = []
        per_lane: dict[str, int] = {}
        for link in layout.links:
            lane = net.getLane(link.in_lane)
            (x0, y0), (x1, y1) = lane.getShape()[-2], lane.getShape()[-1]
            d = math.hypot(x1 - x0, y1 - y0) or 1.0
            ux, uy = (x1 - x0) / d, (y1 - y0) / d
            k = per_lane.get(link.in_lane, 0)
            per_lane[link.in_lane] = k + 1
            back = self.head_radius / scaling + spacing_m * k
            heads.append((link.index, self._world(x1 - ux * back, y1 - uy * back)))
        self.heads = heads
        # the greens, named by the sides they serve and their movements ("N/S R+T")
        self.green_names = [self._green_name(state) for state in layout.green_states]
        # the stretch lanes of each approach (where its queue stands)
        self.stretch_lanes = [tuple(dict.fromkeys([*(s.lane for s in ap.stretch), *ap.lanes])) for ap in layout.approaches]
        if units is None:
            units = [(i, "") for i in range(len(layout.approaches))]
        self.units = list(units)
        self.label_rects = self._place_labels(net, ends)
        self.queue_marks: list[tuple[int, int, tuple[int, int]]] = []
        self._background: Any = None

    # -- geometry ----------------------------------------------------------------------
    def _world(self, x: float, y: float) -> tuple[float, float]:
        """SUMO coordinates (y up) to the frame's, centred on the junction (y down)."""
        return x - self.center[0], -(y - self.center[1])

    def _heading(self, angle_deg: float) -> float:
        """SUMO angle (degrees, 0 north, clockwise) to highway-env heading (radians, y down)."""
        a = math.radians(angle_deg)
        return math.atan2(-math.cos(a), math.sin(a))

    def _green_name(self, state: str) -> str:
        served: dict[int, set[str]] = {}
        for link in self.layout.links:
            if link.approach >= 0 and link.index < len(state) and state[link.index] in "Gg":
                served.setdefault(link.approach, set()).add(link.movement)
        by_moves: dict[str, list[str]] = {}
        for a in sorted(served):
            moves = "+".join(SHORT.get(m, m) for m in MOVEMENT_ORDER if m in served[a])
            by_moves.setdefault(moves, []).append(self.sides[a])
        return "; ".join(f"{'/'.join(sides)} {moves}" for moves, sides in by_moves.items()) or "none"

    def _place_labels(self, net: Any, ends: list) -> list[tuple[Any, list[int]]]:
        """Each approach's label box (its units' lines, one under the other), placed once: beside the road on the
        right-hand side, :data:`LABEL_BACK_M` upstream of the stop bar, moved along the road (or to its other side)
        until it overlaps no box placed before it and lies inside the map. Returns ``(pygame.Rect, unit indices)``
        per box."""
        pygame = self._pygame
        surf = self.surface
        pad = 3
        placed: list[tuple[Any, list[int]]] = []
        by_approach: dict[int, list[int]] = {}
        for u, (a, _prefix) in enumerate(self.units):
            by_approach.setdefault(a, []).append(u)
        for a, members in by_approach.items():
            ap = self.layout.approaches[a]
            lanes = [net.getLane(ln) for ln in ap.lanes]
            (x1, y1), (ux, uy) = ends[a]
            back = min(LABEL_BACK_M, 0.8 * ap.length)
            side = 0.5 * sum(ln.getWidth() for ln in lanes) + 2.0  # the right-hand edge of the road, and a gap
            w = max(self.font.size(self.units[u][1] + LABEL_TEMPLATE)[0] for u in members) + 2 * pad
            h = self.font.get_linesize() * len(members) + 2 * pad
            # in pixels (y down): the right-hand normal, and the way upstream
            nx, ny = uy, ux
            upx, upy = -ux, uy
            rects = []
            for sign in (1.0, -1.0):  # the right-hand side of the road first, then its left
                ax, ay = surf.pos2pix(*self._world(x1 - ux * back + sign * uy * side, y1 - uy * back - sign * ux * side))
                reach = abs(nx) * w / 2 + abs(ny) * h / 2
                cx, cy = ax + sign * nx * reach, ay + sign * ny * reach
                for d in [0, *[s * k for k in range(4, self.size, 4) for s in (1, -1)]]:
                    rect = pygame.Rect(0, 0, w, h)
                    rect.center = (int(round(cx + upx * d)), int(round(cy + upy * d)))
                    rects.append(rect)
            bounds = pygame.Rect(0, 0, self.size, self.size)
            fits = [r for r in rects if bounds.contains(r)]
            free = next((r for r in fits if not any(r.colliderect(p) for p, _ in placed)), None)
            if free is None:  # no room beside its road: the first free spot on a scan of the map
                free = next((pygame.Rect(x, y, w, h) for y in range(0, self.size - h + 1, 4)
                             for x in range(0, self.size - w + 1, 4)
                             if not any(pygame.Rect(x, y, w, h).colliderect(p) for p, _ in placed)),
                            fits[0] if fits else pygame.Rect(0, 0, w, h))
            placed.append((free, members))
        return placed

    # -- a frame -------------------------------------------------------------------------
    def frame(self, api: Any, is_probe: Callable[[str], bool],
              counts: list[tuple[float, float]] | None = None, signal: Any = None) -> np.ndarray:
        """One HxWx3 uint8 frame of the current simulation state: the map, then the panel below it.

        :param api: the libsumo module or TraCI connection.
        :param is_probe: tells whether a vehicle id is a probe.
        :param counts: per unit (as given to the constructor), its estimated and true count, written beside it.
        :param signal: the junction's :class:`envs.signal.TrafficSignal` (its green, transition and time in green,
            for the panel); ``None``: read from SUMO's state.
        """
        pygame = self._pygame
        surf = self.surface
        if self._background is None:  # the roads and the junction, drawn once
            surf.fill(BACKGROUND)
            self._RoadGraphics.display(self.road, surf)
            if len(self.junction_shape) >= 3:
                pygame.draw.polygon(surf, (80, 80, 80), [surf.pos2pix(x, y) for x, y in self.junction_shape])
            self._background = surf.copy()
        else:
            surf.blit(self._background, (0, 0))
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
            v = self._Vehicle(None, np.array(self._world(cx, cy)), self._heading(angle), 0.0)  # no lane lookup
            v.LENGTH = length
            v.WIDTH = api.vehicle.getWidth(vid)
            v.color = PROBE_COLOR if is_probe(vid) else VEHICLE_COLOR
            self._VehicleGraphics.display(v, surf, offscreen=True)
        state = api.trafficlight.getRedYellowGreenState(self.layout.tls_id)
        r = self.head_radius
        for index, (x, y) in self.heads:
            color = SIGNAL_COLORS.get(state[index], OFF_COLOR) if index < len(state) else OFF_COLOR
            pos = surf.pos2pix(x, y)
            pygame.draw.circle(surf, HEAD_OUTLINE, pos, r + 1)
            pygame.draw.circle(surf, color, pos, r)
        self._draw_queue_marks(api, surf)
        for (rect, members) in self.label_rects:
            if counts is None:
                break
            pygame.draw.rect(surf, LABEL_BOX_COLOR, rect)
            y = rect.top + 3
            for u in members:
                est, true = counts[u]
                text = self.font.render(f"{self.units[u][1]}est {est:.1f} / true {true:.0f}", True, LABEL_COLOR,
                                        LABEL_BOX_COLOR)
                surf.blit(text, (rect.left + 3, y))
                y += self.font.get_linesize()
        out = self.frame_surface
        out.blit(surf, (0, 0))
        self._draw_panel(out, api, state, signal)
        frame = pygame.surfarray.array3d(out)  # (W, H, 3)
        return np.ascontiguousarray(np.transpose(frame, (1, 0, 2)), dtype=np.uint8)

    def _draw_queue_marks(self, api: Any, surf: Any) -> None:
        """Per approach whose halted vehicles stand beyond the map's edge: a triangle at the edge, pointing out where
        the nearest of them is, and their number (:attr:`queue_marks`: ``(approach, vehicles, pixel)``)."""
        pygame = self._pygame
        half = self.view_m / 2.0
        marks = []
        for a, lanes in enumerate(self.stretch_lanes):
            beyond, nearest = 0, None
            for lane in lanes:
                for vid in api.lane.getLastStepVehicleIDs(lane):
                    x, y = self._world(*api.vehicle.getPosition(vid))
                    if max(abs(x), abs(y)) <= half or api.vehicle.getSpeed(vid) >= HALTING_MPS:
                        continue
                    beyond += 1
                    if nearest is None or math.hypot(x, y) < math.hypot(*nearest):
                        nearest = (x, y)
            if not beyond:
                continue
            x, y = nearest
            t = half / max(abs(x), abs(y))
            bx, by = x * t, y * t  # where the line from the junction to it leaves the map
            d = math.hypot(bx, by) or 1.0
            ox, oy = bx / d, by / d  # outward, in the frame's coordinates (pixels have the same orientation)
            px, py = surf.pos2pix(bx, by)
            s = 3 * self.head_radius
            px = min(max(px, s), self.size - 1 - s)
            py = min(max(py, s), self.size - 1 - s)
            tip = (px + ox * s * 0.2, py + oy * s * 0.2)
            base = (px - ox * s, py - oy * s)
            pts = [tip, (base[0] - oy * s * 0.6, base[1] + ox * s * 0.6), (base[0] + oy * s * 0.6, base[1] - ox * s * 0.6)]
            pygame.draw.polygon(surf, QUEUE_COLOR, [(int(round(u)), int(round(v))) for u, v in pts])
            text = self.font.render(f"+{beyond}", True, QUEUE_COLOR, LABEL_BOX_COLOR)
            # beside the triangle, across the road's way out
            w, h = text.get_width(), text.get_height()
            cx = px - oy * (s * 0.6 + 4 + w / 2) - ox * s / 2
            cy = py + ox * (s * 0.6 + 4 + h / 2) - oy * s / 2
            tx = min(max(int(round(cx - w / 2)), 0), self.size - w)
            ty = min(max(int(round(cy - h / 2)), 0), self.size - h)
            surf.blit(text, (tx, ty))
            marks.append((a, beyond, (int(px), int(py))))
        self.queue_marks = marks

    def green_text(self, state: str, signal: Any = None) -> str:
        """The panel's signal line: the green shown and for how long, or the yellow or all-red and the next green.

        :param state: SUMO's signal state now.
        :param signal: the junction's :class:`envs.signal.TrafficSignal`, or ``None`` (read from ``state``).
        """
        n = len(self.green_names)
        if signal is None:
            states = list(self.layout.green_states)
            if state in states:
                g = states.index(state)
                return f"green {g + 1}/{n}: {self.green_names[g]}"
            return ("yellow" if "y" in state.lower() else "all-red") + " (between greens)"
        g = int(signal.green)
        if signal.in_transition:
            stage = "yellow" if "y" in state.lower() else "all-red"
            return f"{stage}, then green {g + 1}/{n}: {self.green_names[g]}"
        return f"green {g + 1}/{n}: {self.green_names[g]}, shown {float(signal.elapsed):.0f} s"

    def _draw_panel(self, out: Any, api: Any, state: str, signal: Any) -> None:
        """The panel below the map: the clock and the signal, then the legend on two lines."""
        pygame = self._pygame
        top = self.size
        pygame.draw.rect(out, PANEL_COLOR, pygame.Rect(0, top, self.size, self.panel_px))
        font, line = self.panel_font, self.line_px
        t = float(api.simulation.getTime())
        h, m, sec = int(t // 3600), int(t % 3600 // 60), int(t % 60)
        clock = f"t {h}:{m:02d}:{sec:02d} ({t:.0f} s)" if h else f"t {m}:{sec:02d} ({t:.0f} s)"
        out.blit(font.render(f"{clock}   signal {self.layout.tls_id}   {self.green_text(state, signal)}", True,
                             PANEL_TEXT_COLOR), (6, top + 4))
        swatch = max(8, line - 6)
        rows = [[("box", PROBE_COLOR, "probe"), ("box", VEHICLE_COLOR, "other vehicle"),
                 ("disc", SIGNAL_COLORS["G"], "green"), ("disc", SIGNAL_COLORS["y"], "yellow"),
                 ("disc", SIGNAL_COLORS["r"], "red")],
                [("tri", QUEUE_COLOR, "+N halted beyond the edge"), ("text", LABEL_COLOR, "est / true: estimated / true count")]]
        for k, row in enumerate(rows):
            x, y = 6, top + 4 + (k + 1) * line
            for kind, color, name in row:
                cy = y + line // 2 - 2
                if kind == "box":
                    pygame.draw.rect(out, color, pygame.Rect(x, cy - swatch // 4, swatch, swatch // 2))
                elif kind == "disc":
                    pygame.draw.circle(out, color, (x + swatch // 2, cy), swatch // 2)
                elif kind == "tri":
                    pygame.draw.polygon(out, color, [(x, cy + swatch // 2), (x + swatch, cy + swatch // 2),
                                                     (x + swatch // 2, cy - swatch // 2)])
                if kind != "text":
                    x += swatch + 4
                text = font.render(name, True, color if kind == "text" else PANEL_TEXT_COLOR)
                out.blit(text, (x, y))
                x += text.get_width() + 14

    def close(self) -> None:
        """Release the drawing surfaces."""
        self.surface = None
        self.frame_surface = None
        self._background = None

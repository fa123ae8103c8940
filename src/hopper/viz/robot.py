"""Where the parts of the hopper are, for drawing: points, outlines and a redrawable artist.

The physical points follow ``spec/model.md`` §1: the foot at ``(x_ft, y_ft)``, the hip at
``foot + r e(theta)``, the leg COM at ``foot + r1 e(theta)``, the body COM at
``hip + r2 e(phi)``, with ``e(a) = (sin a, cos a)``.  The shapes drawn around them (a body
rectangle along ``e(phi)`` centred on the body COM, a thicker upper leg sleeve fixed to the hip,
a thin lower leg, a foot disc) are only pictures: their sizes are in :class:`RobotGeometry`,
not in the model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Polygon

from hopper.params import ModelParams
from hopper.state import N_STATE, PHI, THETA, X_FT, Y_FT, R


@dataclass(frozen=True)
class RobotGeometry:
    """Drawing sizes of the robot [m] (pictures only; the physics is in ``ModelParams``).

    Attributes
    ----------
    body_length : length of the body rectangle along ``e(phi)``; ``None`` uses ``2 r2`` so the
        rectangle runs from the hip to ``2 r2`` beyond it, centred on the body COM.
    body_width : width of the body rectangle across ``e(phi)``.
    sleeve_length : length of the upper leg (the actuator and spring housing) from the hip
        towards the foot; kept below the shortest leg seen on hard landings (``r`` about 0.48 m).
    sleeve_width : width of the upper leg.
    foot_radius : radius of the foot disc.
    hip_radius : radius of the hip pivot disc.
    """

    body_length: float | None = None
    body_width: float = 0.12
    sleeve_length: float = 0.35
    sleeve_width: float = 0.055
    foot_radius: float = 0.025
    hip_radius: float = 0.018

    def __post_init__(self) -> None:
        for name in ("body_width", "sleeve_length", "sleeve_width", "foot_radius", "hip_radius"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}={v!r} must be a positive finite length [m]")
        if self.body_length is not None and not (
            np.isfinite(self.body_length) and self.body_length > 0
        ):
            raise ValueError(f"body_length={self.body_length!r} must be a positive length or None")

    def resolved_body_length(self, params: ModelParams) -> float:
        """The body rectangle's length [m] for ``params`` (``2 r2`` unless set)."""
        if self.body_length is not None:
            return float(self.body_length)
        # A body with r2 = 0 (COM at the hip) still needs a visible size.
        return max(2.0 * params.r2, 4.0 * self.body_width)


@dataclass(frozen=True, eq=False)
class RobotPoints:
    """Points of the robot [m], each ``S + (2,)`` for states of shape ``S + (12,)``.

    Attributes
    ----------
    foot, hip, leg_com, body_com, com : the foot, the hip, the leg and body COMs and the
        whole-robot COM ``(m leg_com + M body_com) / (m + M)``.
    e_leg, e_body : unit vectors ``e(theta)`` (foot to hip) and ``e(phi)`` (hip to body COM).
    """

    foot: np.ndarray
    hip: np.ndarray
    leg_com: np.ndarray
    body_com: np.ndarray
    com: np.ndarray
    e_leg: np.ndarray
    e_body: np.ndarray


def _states(states: np.ndarray) -> np.ndarray:
    x = np.asarray(states, dtype=np.float64)
    if x.ndim == 0 or x.shape[-1] != N_STATE:
        raise ValueError(f"states has shape {np.shape(states)}; expected (..., {N_STATE})")
    return x


def _unit(angle: np.ndarray) -> np.ndarray:
    """``e(angle) = (sin, cos)``: angles from vertical, positive towards +x (model.md §1)."""
    return np.stack([np.sin(angle), np.cos(angle)], axis=-1)


def robot_points(states: np.ndarray, params: ModelParams) -> RobotPoints:
    """Foot, hip, COMs and axis directions of states ``(12,)`` or ``(..., 12)`` (model.md §1)."""
    x = _states(states)
    foot = np.stack([x[..., X_FT], x[..., Y_FT]], axis=-1)
    e_leg = _unit(x[..., THETA])
    e_body = _unit(x[..., PHI])
    hip = foot + x[..., R, None] * e_leg
    leg_com = foot + params.r1 * e_leg
    body_com = hip + params.r2 * e_body
    com = (params.m * leg_com + params.M * body_com) / (params.m + params.M)
    return RobotPoints(foot, hip, leg_com, body_com, com, e_leg, e_body)


def _rectangle(start: np.ndarray, axis: np.ndarray, length: float, width: float) -> np.ndarray:
    """Corners ``S + (4, 2)`` of rectangles from ``start`` along unit ``axis`` (``S + (2,)``)."""
    normal = np.stack([axis[..., 1], -axis[..., 0]], axis=-1)
    end = start + length * axis
    half = 0.5 * width * normal
    return np.stack([start + half, end + half, end - half, start - half], axis=-2)


def body_outline(
    states: np.ndarray, params: ModelParams, geometry: RobotGeometry | None = None
) -> np.ndarray:
    """Corners ``S + (4, 2)`` [m] of the body rectangle along ``e(phi)`` about the body COM."""
    g = geometry if geometry is not None else RobotGeometry()
    pts = robot_points(states, params)
    length = g.resolved_body_length(params)
    start = pts.body_com - 0.5 * length * pts.e_body
    return _rectangle(start, pts.e_body, length, g.body_width)


def body_ends(
    states: np.ndarray, params: ModelParams, geometry: RobotGeometry | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The two ends ``(near the hip, far)`` of the body's axis, each ``S + (2,)`` [m]."""
    g = geometry if geometry is not None else RobotGeometry()
    pts = robot_points(states, params)
    half = 0.5 * g.resolved_body_length(params) * pts.e_body
    return pts.body_com - half, pts.body_com + half


def sleeve_outline(
    states: np.ndarray, params: ModelParams, geometry: RobotGeometry | None = None
) -> np.ndarray:
    """Corners ``S + (4, 2)`` [m] of the upper leg: from the hip towards the foot along the leg.

    The sleeve is never drawn longer than the leg itself, so a very short leg stays readable.
    """
    g = geometry if geometry is not None else RobotGeometry()
    x = _states(states)
    pts = robot_points(x, params)
    length = np.minimum(g.sleeve_length, np.maximum(x[..., R], 0.0))
    start = pts.hip - length[..., None] * pts.e_leg
    normal = np.stack([pts.e_leg[..., 1], -pts.e_leg[..., 0]], axis=-1)
    half = 0.5 * g.sleeve_width * normal
    return np.stack([start + half, pts.hip + half, pts.hip - half, start - half], axis=-2)


def extent(
    states: np.ndarray, params: ModelParams, geometry: RobotGeometry | None = None
) -> tuple[float, float, float, float]:
    """``(x_min, x_max, y_min, y_max)`` [m] covering every drawn part of the finite states."""
    g = geometry if geometry is not None else RobotGeometry()
    x = _states(states).reshape(-1, N_STATE)
    x = x[np.all(np.isfinite(x[:, :5]), axis=1)]
    if x.shape[0] == 0:
        raise ValueError("no finite state to draw")
    pts = robot_points(x, params)
    cloud = np.concatenate(
        [
            body_outline(x, params, g).reshape(-1, 2),
            sleeve_outline(x, params, g).reshape(-1, 2),
            pts.foot - g.foot_radius,
            pts.foot + g.foot_radius,
        ]
    )
    lo = cloud.min(axis=0)
    hi = cloud.max(axis=0)
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


class RobotArtist:
    """The matplotlib artists of one drawn robot; :meth:`set_state` moves them (animations).

    Drawing order within one robot (by ``zorder``): lower leg, upper leg, body, hip and foot,
    so the pivots stay visible on top of the fills.
    """

    def __init__(
        self,
        ax: Axes,
        params: ModelParams,
        *,
        geometry: RobotGeometry | None = None,
        facecolor: Any = "white",
        edgecolor: Any = "black",
        linewidth: float = 0.6,
        alpha: float = 1.0,
        zorder: float = 2.0,
    ) -> None:
        self.params = params
        self.geometry = geometry if geometry is not None else RobotGeometry()
        g = self.geometry
        nowhere = np.zeros((4, 2))
        common = {"edgecolor": edgecolor, "linewidth": linewidth, "alpha": alpha}
        self.leg = Line2D(
            [0, 0],
            [0, 0],
            color=edgecolor,
            linewidth=1.2 * linewidth + 0.4,
            alpha=alpha,
            solid_capstyle="round",
            zorder=zorder,
        )
        self.sleeve = Polygon(
            nowhere, closed=True, facecolor=facecolor, zorder=zorder + 0.1, gid="robot-sleeve",
            **common,
        )  # fmt: skip
        self.body = Polygon(
            nowhere, closed=True, facecolor=facecolor, zorder=zorder + 0.2, gid="robot-body",
            **common,
        )  # fmt: skip
        self.hip = Circle(
            (0, 0), g.hip_radius, facecolor=edgecolor, edgecolor=edgecolor, linewidth=0,
            alpha=alpha, zorder=zorder + 0.3,
        )  # fmt: skip
        self.foot = Circle(
            (0, 0), g.foot_radius, facecolor=edgecolor, edgecolor=edgecolor, linewidth=0,
            alpha=alpha, zorder=zorder + 0.3,
        )  # fmt: skip
        ax.add_line(self.leg)
        for patch in (self.sleeve, self.body, self.hip, self.foot):
            ax.add_patch(patch)

    @property
    def artists(self) -> list[Any]:
        return [self.leg, self.sleeve, self.body, self.hip, self.foot]

    def set_state(self, state: np.ndarray) -> None:
        """Move the robot to one state ``(12,)``."""
        x = _states(state)
        if x.ndim != 1:
            raise ValueError(f"state has shape {x.shape}; expected ({N_STATE},)")
        pts = robot_points(x, self.params)
        self.leg.set_data([pts.foot[0], pts.hip[0]], [pts.foot[1], pts.hip[1]])
        self.sleeve.set_xy(sleeve_outline(x, self.params, self.geometry))
        self.body.set_xy(body_outline(x, self.params, self.geometry))
        self.hip.center = (float(pts.hip[0]), float(pts.hip[1]))
        self.foot.center = (float(pts.foot[0]), float(pts.foot[1]))

    def set_facecolor(self, color: Any) -> None:
        self.sleeve.set_facecolor(color)
        self.body.set_facecolor(color)


def draw_robot(
    ax: Axes,
    state: np.ndarray,
    params: ModelParams,
    **style: Any,
) -> RobotArtist:
    """Draw the robot at one state ``(12,)`` on ``ax``; ``style`` goes to :class:`RobotArtist`."""
    artist = RobotArtist(ax, params, **style)
    artist.set_state(state)
    return artist

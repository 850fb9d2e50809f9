"""GradElastic/Shape-v0: press an elasto-plastic body into a target outline."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from ..sim.checks import ParameterError
from .base import TabletopEnv

__all__ = ["ShapeEnv", "IouTask", "TARGETS", "ONE_SIDED_TARGETS", "target_outline",
           "outline_iou"]

# The default target family (the ``targets`` keyword of scenes/shape.yaml),
# drawn uniformly at reset (see target_outline for the kinds): two depths of each
# kind, two-sided (an ellipse, a squeeze from opposite sides) and one-sided (a
# flattened side, a dent). Every target has the body's rest area, so plastic creep
# (which keeps the area) can reach it. With the 40-element default mesh the
# undeformed disk starts at IoU 0.81 / 0.78 (ellipse_1.4, ellipse_1.5), 0.77 / 0.80
# (squeeze_0.65, squeeze_0.7), 0.78 / 0.82 (flat_0.4, flat_0.5) and 0.82 / 0.78
# (dent_0.7, dent_0.9), below success_threshold (0.88); a scripted "press the side
# where the body sticks out most, and stay on it until it is in" policy
# (agents.wrappers.ShapePressScript) reaches 0.88 in 100 of 100 episodes (seeds
# 1000000-1000099), the two-sided kinds in 47-140 steps on average (of the 200).
TARGETS = ("ellipse_1.4", "ellipse_1.5", "squeeze_0.65", "squeeze_0.7",
           "flat_0.4", "flat_0.5", "dent_0.7", "dent_0.9")
# The kinds a single press from one side reaches (the family before the two-sided
# kinds came back; pass targets=list(ONE_SIDED_TARGETS) for it).
ONE_SIDED_TARGETS = ("flat_0.4", "flat_0.5", "dent_0.7", "dent_0.9")
OUTLINE_POINTS = 32
RASTER = 48


def _parameter(kind: str) -> float:
    try:
        return float(kind.split("_", 1)[1])
    except (IndexError, ValueError):
        raise ValueError(f"target {kind!r} needs a number after '_' (e.g. 'ellipse_1.4')") from None


def target_outline(kind: str, area: float, angle: float, n: int = 128) -> np.ndarray:
    """Counter-clockwise outline ``(n, 2)`` of the given area, its centroid at the origin.

    ``kind`` is ``ellipse_R`` (axis ratio ``R``), ``flat_F`` (a disk cut by one
    chord at ``F`` of its radius), ``squeeze_F`` (cut by two opposite chords),
    ``dent_D`` (a disk whose radius dips by ``D`` around one side, a bean) or
    ``bar`` (a rounded bar of aspect 2.5); then scaled to ``area`` and turned by
    ``angle``.
    """
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    if kind.startswith("ellipse_"):
        ratio = _parameter(kind)
        pts = np.stack([ratio**0.5 * c, ratio**-0.5 * s], axis=1)
    elif kind.startswith("flat_") or kind.startswith("squeeze_"):
        f = _parameter(kind)
        # the unit disk cut by the chord x = f (and x = -f for squeeze), as r(t)
        r = np.ones(n)
        ok = c > 1e-9
        r[ok] = np.minimum(1.0, f / c[ok])
        if kind.startswith("squeeze_"):
            ok = c < -1e-9
            r[ok] = np.minimum(r[ok], -f / c[ok])
        pts = np.stack([r * c, r * s], axis=1)
    elif kind == "bar":
        e = 2.0 / 6.0  # superellipse, exponent 6
        pts = np.stack([2.5**0.5 * np.sign(c) * np.abs(c) ** e, 2.5**-0.5 * np.sign(s) * np.abs(s) ** e], 1)
    elif kind.startswith("dent_"):
        depth = _parameter(kind)
        r = 1.0 - depth * np.exp(-((np.angle(np.exp(1j * t))) ** 2) / (2 * 0.6**2))
        pts = np.stack([r * c, r * s], axis=1)
    else:
        raise ValueError(f"unknown target {kind!r}; allowed: ellipse_R, flat_F, squeeze_F, dent_D, bar")
    x, y = pts[:, 0], pts[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    raw = 0.5 * np.sum(cross)
    # centre on the area centroid, the point compared with the body's centre of mass
    centroid = np.stack([np.sum((x + np.roll(x, -1)) * cross), np.sum((y + np.roll(y, -1)) * cross)])
    pts = (pts - centroid / (6.0 * raw)) * np.sqrt(area / raw)
    c, s = np.cos(angle), np.sin(angle)
    return pts @ np.array([[c, s], [-s, c]])


def resample_closed(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` points evenly spaced by arc length along a closed polyline."""
    closed = np.vstack([points, points[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    u = np.linspace(0.0, s[-1], n, endpoint=False)
    return np.stack([np.interp(u, s, closed[:, k]) for k in range(2)], axis=1)


def _raster(loops: list[np.ndarray], centre: np.ndarray, half: float) -> np.ndarray:
    """Even-odd fill of closed loops on a ``RASTER x RASTER`` grid over
    ``centre +- half``; holes come out empty because their loops are filled again."""
    img = Image.new("1", (RASTER, RASTER), 0)
    draw = ImageDraw.Draw(img)
    scale = RASTER / (2.0 * half)
    acc = np.zeros((RASTER, RASTER), dtype=bool)
    for loop in loops:
        img.paste(0, (0, 0, RASTER, RASTER))
        pix = (loop - centre + half) * scale
        draw.polygon(pix.ravel().tolist(), fill=1)  # x0, y0, x1, y1, ...: one list, not pairs
        acc ^= np.asarray(img, dtype=bool)
    return acc


def raster_iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / union) if union else 0.0


def outline_iou(loops: list[np.ndarray], target: np.ndarray, half: float) -> float:
    """Intersection over union of the region inside ``loops`` and inside the
    ``target`` outline, both rastered around the target's centre (its origin)."""
    centre = np.zeros(2)
    return raster_iou(_raster(loops, centre, half), _raster([target], centre, half))


class IouTask:
    """The shaping task's rewards, shared by Shape-v0 and Shape3D-v0 (mixed in before
    the tabletop scene): the change of the IoU with the target (``self.iou()``, last
    value in ``self._iou``), the gap to the body, a bonus at ``success_threshold``."""

    success_bonus = 10.0
    iou_weight = 50.0
    contact_weight = 0.2

    def _reset_info(self) -> dict:
        return {"iou": self._iou, "target_index": self.target_index, "is_success": False}

    def _task_step(self):
        iou = self.iou()
        change = self.iou_weight * (iou - self._iou)
        self._iou = iou
        contact = -self.contact_weight * self.manipulator_gap() / self._half
        success = iou >= self.config["success_threshold"]
        bonus = self.success_bonus if success else 0.0
        terms = {
            "reward_iou": change,
            "reward_contact": contact,
            "reward_success": bonus,
            "iou": iou,
            "target_index": self.target_index,
        }
        return change + contact + bonus, success, terms


class ShapeEnv(IouTask, TabletopEnv):
    """
    ## Description

    An elasto-plastic body (a firm clay-like disk by default) lies on a table
    seen from above; a rigid circle driven by a velocity command presses it. Past
    a yield strain the body's rest shape creeps toward its deformed shape (keeping
    its area), so dents stay. The task is to shape the body into a target outline
    drawn at every reset from a family a single pusher can reach, all of the
    body's area and at a random orientation. The default family (``targets``)
    holds two depths of four kinds: an ellipse (``ellipse_1.4``, ``ellipse_1.5``,
    aspect ratio 1.4 or 1.5) and a disk flattened on two opposite sides, cut by
    chords at 0.65 or 0.7 of its radius (``squeeze_0.65``, ``squeeze_0.7``), which
    need presses from opposite sides in turn; a disk with one side flattened, cut
    by a chord at 0.4 or 0.5 of its radius (``flat_0.4``, ``flat_0.5``), and a disk
    with a dent, a bean (``dent_0.7``, ``dent_0.9``), one-sided presses. The
    target is compared
    with the body's outline wherever the body is: the target is
    centred on the body's centre of mass.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: the circle's velocity command ``(vx, vy)`` as a
    fraction of ``manipulator_speed``; clipped to ``[-1, 1]``; NaN/inf or a wrong
    shape raises ``ValueError`` and changes nothing.

    ## Observation Space

    ``Box(-1, 1, (2 S + 8 + 64,), float32)``, positions divided by
    ``arena_half_size`` and velocities by ``manipulator_speed``, ``S`` surface
    vertices:

    | Index            | Observation                                              |
    |------------------|----------------------------------------------------------|
    | 0 .. 2S-1        | surface vertices ``x0, y0, ...`` in loop order           |
    | 2S, 2S+1         | circle centre                                            |
    | 2S+2, 2S+3       | circle velocity                                          |
    | 2S+4, 2S+5       | body centre of mass                                      |
    | 2S+6, 2S+7       | body centre-of-mass velocity                             |
    | 2S+8 .. 2S+71    | target outline, 32 points ``x, y`` evenly spaced, placed |
    |                  | on the body's centre of mass                             |

    ## Rewards

    - ``reward_iou``: ``50 x`` the change of the IoU between the body and the
      target this step (both rastered on a 48 x 48 grid around the body);
    - ``reward_contact``: ``-0.2 x`` the gap between the circle's rim and the
      body's surface (arena units);
    - ``reward_success``: ``+10`` on the step that reaches ``success_threshold``.

    ## Starting State

    The body at rest, undeformed, centred within ``0.1`` of the arena centre; a
    target kind and orientation drawn uniformly; the circle at rest clear of the
    body.

    ## Episode End

    - Termination: IoU >= ``success_threshold`` (0.88 by default; the undeformed
      disk starts at 0.77-0.82 against every target) (``info["is_success"]``).
    - Truncation: ``max_episode_steps`` (200) or a simulator divergence
      (``info["diverged"] = True``).

    ## Arguments

    As for ``GradElastic/Push-v0`` (``shape``, ``size``, ``body_diameter``,
    ``young_modulus`` (15000 Pa: a soft clay paste), ``poisson_ratio`` (0),
    ``density`` (1500 kg/m³), ``stiffness``, ``volume_stiffness``, ``damping``,
    ``table_friction``, ``control_dt``, ``manipulator_radius``, ``manipulator_speed``,
    ``manipulator_friction``, ``grade``, ``max_level``, ``element_budget``,
    ``arena_half_size``, ``randomize``, ``render_width``, ``render_height``), plus
    ``plastic_yield`` (strain at which creep starts), ``plastic_creep`` (creep
    rate, 1/s), ``plastic_cap`` (largest relative change of an element's rest
    shape), ``success_threshold`` (an IoU in ``(0, 1]``) and ``targets`` (a
    list of target kinds, see ``target_outline``: ``ellipse_R``, ``flat_F``,
    ``squeeze_F``, ``dent_D``, ``bar``); defaults from
    ``gradelastic_env/envs/scenes/shape.yaml`` (package data). An unknown keyword
    raises ``TypeError``, a bad value ``ValueError`` naming the keyword.
    ``info`` holds ``elements``, ``vertices``, ``substeps``, ``contact_force``,
    ``diverged``, ``is_success``, ``iou``, ``target_index`` (the drawn target's index
    in ``targets``; its name is ``env.unwrapped.target_kind``), the reward terms and
    the ``randomize`` draws: numbers and arrays only, so vector envs and other
    frameworks can batch them.

    ## Version History

    - v0: initial version (the first draft's family: ``ellipse_1.4``,
      ``squeeze_0.7`` and one-sided presses; then one-sided presses only; now
      two depths of each of the four kinds). Since: ``poisson``, a
      goal blend that added energy, was replaced by ``volume_stiffness``, a volume
      energy; ``info["target"]`` (a name) became ``info["target_index"]``;
      ``max_substeps``, the native ``gymnasium.make_vec`` batch
      (``ShapeVectorEnv``), SI materials (the former ``stiffness`` 20 at ``density``
      1 is ``young_modulus`` 15000 at 1500) and ``randomize`` as in Push-v0.
    """

    scene_name = "shape"
    task_keywords = ("plastic_yield", "plastic_creep", "plastic_cap", "success_threshold", "targets")
    plastic = True

    def __init__(self, render_mode: str | None = None, **kwargs):
        super().__init__(render_mode=render_mode, **kwargs)
        for kind in self.config["targets"]:
            try:
                target_outline(kind, 1.0, 0.0, n=8)
            except ValueError as exc:
                raise ParameterError("targets", f"a list of target kinds ({exc})",
                                     list(self.config["targets"])) from None

    def _goal_size(self) -> int:
        return 2 * OUTLINE_POINTS

    def _rest_area(self) -> float:
        return float(self.mesh.element_volume.sum())

    def _sample_task(self) -> None:
        rng = self.np_random
        targets = self.config["targets"]
        self.target_index = int(rng.integers(len(targets)))
        self.target_kind = targets[self.target_index]
        angle = float(rng.uniform(0.0, np.pi))
        self.set_target(target_outline(self.target_kind, self._rest_area(), angle))
        body = rng.uniform(-0.1, 0.1, size=2) * self._half
        self._place(body, self._sample_manipulator_start(body))
        self._iou = self.iou()

    def set_target(self, outline: np.ndarray) -> None:
        """Make ``outline`` (closed, ``(n, 2)``, around the origin) the target."""
        self._target = np.asarray(outline, dtype=np.float64)
        self._target_points = resample_closed(self._target, OUTLINE_POINTS)
        self._iou_half = 0.75 * float(np.ptp(self._target, axis=0).max()) + 0.05
        # The target sits on the body's centre: its raster is fixed until it changes.
        self._target_raster = _raster([self._target], np.zeros(2), self._iou_half)

    def iou(self) -> float:
        """IoU of the body's outline with the target centred on the body."""
        x = self.world.positions
        centre = self.body_centre()
        loops = [x[loop] - centre for loop in self._loops]
        return raster_iou(_raster(loops, np.zeros(2), self._iou_half), self._target_raster)

    def _goal_observation(self) -> np.ndarray:
        return ((self._target_points + self.body_centre()) / self._half).ravel()

    def _render_goal(self) -> dict:
        return {"target_outline": self._target + self.body_centre()}

"""The synthetic scenes: rooms, viewing plans and conditions.

=========  ==============================================================================
calm       a viewer standing in a gallery looks at five well-lit, textured paintings in
           turn, with calm head turns (35-70 deg/s)
fast       fast head turns (up to 300 deg/s) with motion blur, camera flashes, turning
           away to the floor and a bare wall, a dark low-texture painting
crowd      a calm viewer while people keep walking between them and the paintings
           (one of them the dark night photograph of a rocket launch)
walk       a walk of >= 60 s along a 24 m wall with eight paintings seen obliquely,
           one of them low in contrast
walk_back  a walk of >= 60 s along the first 15 m of that wall and back: its first and
           last fifths see the same paintings, which is what a drift ratio compares
closeup    one large painting (2.4 m wide) looked at from a step away (0.7-2.0 m): it
           fills about 60-150 % of the view's width, the look wanders over it and past its
           edges (it leaves the view in part), and people pass in front of it
=========  ==============================================================================
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache

import cv2
import numpy as np

from .motion import Dwell, Fixation, Path, min_jerk, yaw_pitch
from .world import Array, Image, Painting, Person, Room, person_texture

__all__ = ["Scene", "SCENES", "build_scene", "scene_names"]


@dataclass
class Scene:
    """A synthetic scene: its room, the plan of what is looked at when, the walk, flashes (s)
    and the video's exposure drift and noise (grey levels)."""
    name: str
    room: Room
    plan: list[Dwell]
    path: Path
    flashes: list[float] = field(default_factory=list)
    exposure_drift: float = 0.08
    noise_sigma: float = 2.0


def _to_bgr(img: np.ndarray, long_side: int = 640) -> Image:
    if img.dtype == bool:
        img = img.astype(np.uint8) * 255
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_RGBA2BGR)
    else:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    scale = long_side / max(img.shape[:2])
    if scale < 1:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(img)


@cache
def picture(name: str) -> Image:
    """A painting image (BGR) from the photographs scikit-image ships."""
    import skimage.data as data

    if name == "nebula":  # dark and low in texture: the Hubble deep field, darkened
        img = _to_bgr(data.hubble_deep_field())
        return np.ascontiguousarray((img.astype(np.float32) * 0.55).astype(np.uint8))
    if name == "moon_pale":  # low contrast: the moon photograph, contrast halved
        img = _to_bgr(data.moon()).astype(np.float32)
        return np.clip((img - img.mean()) * 0.5 + 150, 0, 255).astype(np.uint8)
    return _to_bgr(getattr(data, name)())


def _hang(name: str, wall: int, centre_s: float, width: float, room_h: float,
          centre_height: float = 1.55) -> Painting:
    img = picture(name)
    h = width * img.shape[0] / img.shape[1]
    return Painting(name, wall, centre_s - width / 2, room_h - centre_height - h / 2, width, img)


def painting_point(room: Room, p: Painting, u: float, v: float) -> Array:
    face = room.faces[p.wall]
    return face.point(np.array([p.s0 + u * p.width]), np.array([p.t0 + v * p.height]))[0]


# ------------------------------------------------------------------------ planning
Target = tuple[int | None, Callable[[], Array], Array]
Targets = Callable[[int, Array], Target]

def _turn_fraction(amp: float, limit: float = np.radians(25.0)) -> float:
    """Share of a minimum-jerk turn of ``amp`` rad after which the target is within
    ``limit`` of the head."""
    if amp <= limit:
        return 0.0
    x = np.linspace(0, 1, 2001)
    return float(x[np.argmax(min_jerk(x) >= 1 - limit / amp)])


def _fixations(rng: np.random.Generator, start: float, end: float,
               point_fn: Callable[[], Array]) -> list[Fixation]:
    out, t = [], start
    while t < end - 0.15:
        dur = float(rng.uniform(0.18, 0.5))
        out.append(Fixation(t, min(t + dur, end), point_fn()))
        t += dur + float(rng.uniform(0.025, 0.05))
    return out


def _plan(rng: np.random.Generator, room: Room, path: Path, seconds: float,
          targets: Targets,
          dwell_range: tuple[float, float], speed_range_deg: tuple[float, float]) -> list[Dwell]:
    plan: list[Dwell] = []
    t, k, prev_dir = 0.0, 0, None
    while t < seconds:
        pos = path.position(np.array([t]))[0]
        target, point_fn, centre = targets(k, pos)
        d = (centre - pos) / np.linalg.norm(centre - pos)
        speed = np.radians(rng.uniform(*speed_range_deg))
        amp = 0.0 if prev_dir is None else float(np.arccos(np.clip(d @ prev_dir, -1, 1)))
        span = max(0.15, 1.875 * amp / speed)
        first = t + _turn_fraction(amp) * span + (0.03 if k else 0.0)
        end = t + float(rng.uniform(*dwell_range))
        end = max(end, first + 0.8)  # at least a fixation or two
        plan.append(Dwell(target, centre, t, end, speed, _fixations(rng, first, end, point_fn)))
        prev_dir, t, k = d, end, k + 1
    return plan


def _painting_targets(rng: np.random.Generator, room: Room, order: list[int],
                      off_share: float = 0.08):
    def targets(k: int, pos: Array | None = None) -> Target:  # noqa: ARG001
        idx = order[k % len(order)]
        p = room.paintings[idx]

        def point() -> Array:
            if rng.random() < off_share:  # the frame, the label or the wall beside it
                u = float(rng.choice([-0.12, 1.1, 1.25]))
                return painting_point(room, p, u, float(rng.uniform(0.3, 0.9)))
            return painting_point(room, p, *rng.uniform(0.06, 0.94, size=2))

        return idx, point, painting_point(room, p, 0.5, 0.5)

    return targets


def _sweep(room: Room, path: Path, rng: np.random.Generator) -> list[int]:
    """Paintings in the order of their direction from the viewer (a calm look around the
    room, wall by wall), from a random one, left to right or back."""
    pos = path.position(np.array([0.0]))[0]
    yaw = [float(yaw_pitch(painting_point(room, p, 0.5, 0.5) - pos)[0]) for p in room.paintings]
    order = list(np.argsort(yaw))
    if rng.random() < 0.5:
        order.reverse()
    k = int(rng.integers(len(order)))
    return order[k:] + order[:k]


def _standing(x: float, z: float) -> Path:
    return Path(np.array([0.0, 1e6]), np.array([[x, z], [x, z]]))


def _gallery(names: list[str], seed: int, people: tuple[Person, ...] = ()) -> Room:
    h = 3.2
    paintings = (
        _hang(names[0], 0, 2.0, 1.1, h),
        _hang(names[1], 0, 5.0, 1.3, h),
        _hang(names[2], 0, 8.0, 1.0, h),
        _hang(names[3], 1, 4.5, 1.2, h),
        _hang(names[4], 3, 4.0, 1.1, h),
    )
    return Room(10.0, 8.0, h, paintings, people, seed)


# ------------------------------------------------------------------------ scenes
def calm(rng: np.random.Generator, seconds: float, seed: int) -> Scene:
    room = _gallery(["astronaut", "coffee", "chelsea", "coins", "immunohistochemistry"], seed)
    path = _standing(5.0, 4.6)
    order = _sweep(room, path, rng)
    plan = _plan(rng, room, path, seconds, _painting_targets(rng, room, order), (2.5, 4.5),
                 (35.0, 70.0))
    return Scene("calm", room, plan, path, exposure_drift=0.05)


def fast(rng: np.random.Generator, seconds: float, seed: int) -> Scene:
    room = _gallery(["coffee", "nebula", "astronaut", "chelsea", "retina"], seed)
    path = _standing(5.0, 4.2)
    paint = _painting_targets(rng, room, list(rng.permutation(5)))
    away = [np.array([5.0, 0.0, 2.4]), np.array([6.0, -1.5, 0.0]), np.array([3.5, 0.0, 5.5])]

    def targets(k: int, pos: Array) -> Target:
        if k % 4 != 3:
            return paint(k - k // 4)
        centre = away[(k // 4) % len(away)]  # turn away: the floor, the bare south wall
        on_floor = centre[1] == 0.0
        spread = np.array([1.0, 0.0, 1.0]) if on_floor else np.array([1.0, 1.0, 0.0])
        return None, lambda: centre + rng.normal(0, 0.25, 3) * spread, centre

    plan = _plan(rng, room, path, seconds, targets, (1.2, 2.8), (180.0, 300.0))
    flashes = sorted(float(t) for t in rng.uniform(0.5, seconds - 0.5, size=max(1, int(seconds / 4))))
    return Scene("fast", room, plan, path, flashes=flashes, exposure_drift=0.12, noise_sigma=3.0)


def crowd(rng: np.random.Generator, seconds: float, seed: int) -> Scene:
    people = []
    t = -2.0
    while t < seconds:
        leftwards = rng.random() < 0.5
        z = float(rng.uniform(5.6, 6.8))
        speed = float(rng.uniform(0.9, 1.5))
        x0 = 10.5 if leftwards else -0.5
        direction = np.array([-1.0 if leftwards else 1.0, 0.0, 0.0])
        people.append(Person(np.array([x0, 0.0, z]), direction, speed, t, t + 11.0 / speed,
                             person_texture(rng, 200.0)))
        t += float(rng.uniform(0.8, 2.0))
    room = _gallery(["chelsea", "astronaut", "coffee", "rocket", "camera"], seed, tuple(people))
    path = _standing(5.0, 4.6)
    order = [0, 1, 2, 1, 0, 2]
    plan = _plan(rng, room, path, seconds, _painting_targets(rng, room, order), (2.5, 4.5),
                 (35.0, 70.0))
    return Scene("crowd", room, plan, path, exposure_drift=0.05)


WALL = ["astronaut", "coffee", "moon_pale", "chelsea", "rocket", "immunohistochemistry", "camera",
        "retina"]
"""The walks' wall, left to right: a painting every 2.8 m along 24 m."""
WALK_SPEED = 0.55  # m/s


def _wall_room(rng: np.random.Generator, seed: int) -> Room:
    h = 3.2
    paintings = tuple(_hang(n, 0, 2.2 + 2.8 * i, float(rng.uniform(0.9, 1.3)), h)
                      for i, n in enumerate(WALL))
    return Room(24.0, 7.0, h, paintings, (), seed)


def _stop_x(room: Room, i: int) -> float:
    return room.paintings[i].s0 + room.paintings[i].width / 2


def _walk_to(rng: np.random.Generator, stops: list[float], end_x: float, waypoints: list[list[float]]
             ) -> None:
    """Walk on from the last waypoint ``[t, x]`` past ``stops`` (x, each a stop of 3-5 s
    in front of a painting) to ``end_x``, appending the waypoints."""
    t, x = waypoints[-1]
    for stop in stops:
        t += abs(stop - x) / WALK_SPEED
        t_leave = t + float(rng.uniform(3.0, 5.0))
        waypoints += [[t, stop], [t_leave, stop]]
        t, x = t_leave, stop
    waypoints.append([t + abs(end_x - x) / WALK_SPEED, end_x])


def _wall_path(waypoints: list[list[float]], seconds: float) -> Path:
    """The walk 2.5 m from the wall; its last leg stretched to end at ``seconds``."""
    w = np.array(waypoints)
    w[-1, 0] = max(w[-1, 0], seconds)
    return Path(w[:, 0], np.column_stack([w[:, 1], np.full(len(w), 4.5)]))


def _ahead_targets(rng: np.random.Generator, room: Room) -> Targets:
    """The painting 10..60 deg ahead in the walking direction (oblique), else the one most
    in front; the direction is the one of the last move between two calls."""
    paint = _painting_targets(rng, room, list(range(len(room.paintings))), off_share=0.06)
    centres = np.array([painting_point(room, p, 0.5, 0.5) for p in room.paintings])
    last_x: float | None = None
    sign = 1.0

    def targets(k: int, pos: Array) -> Target:  # noqa: ARG001
        nonlocal last_x, sign
        if last_x is not None and abs(pos[0] - last_x) > 1e-3:
            sign = float(np.sign(pos[0] - last_x))
        last_x = float(pos[0])
        yaw, _ = yaw_pitch(centres - pos)
        deg = np.degrees(yaw) * sign
        ahead = np.nonzero((deg > 10) & (deg < 60))[0]
        if sign < 0:
            ahead = ahead[::-1]  # the nearest ahead first
        idx = int(ahead[0]) if ahead.size and rng.random() < 0.7 else int(np.argmin(np.abs(yaw)))
        return paint(idx)

    return targets


def walk(rng: np.random.Generator, seconds: float, seed: int) -> Scene:
    room = _wall_room(rng, seed)
    # walk from x=1 to x=23 at z=4.5 (2.5 m from the wall) with stops at a few paintings
    stops = sorted(rng.choice(len(WALL), size=3, replace=False))
    waypoints = [[0.0, 1.0]]
    _walk_to(rng, [_stop_x(room, i) for i in stops], 23.0, waypoints)
    path = _wall_path(waypoints, seconds)
    plan = _plan(rng, room, path, seconds, _ahead_targets(rng, room), (2.0, 3.5), (50.0, 90.0))
    return Scene("walk", room, plan, path, exposure_drift=0.08)


def walk_back(rng: np.random.Generator, seconds: float, seed: int) -> Scene:
    """Along the walk's wall to x=15 and back, stopping once each way: the first and the
    last fifth see the same paintings from alike distances, so their errors compare."""
    room, turn = _wall_room(rng, seed), 15.0
    before = [i for i in range(len(WALL)) if _stop_x(room, i) < turn]
    out, back = (_stop_x(room, before[i]) for i in rng.choice(len(before), size=2, replace=False))
    waypoints = [[0.0, 1.0]]
    _walk_to(rng, [out], turn, waypoints)
    waypoints.append([waypoints[-1][0] + 1.5, turn])  # turning round
    _walk_to(rng, [back], 1.0, waypoints)
    path = _wall_path(waypoints, seconds)
    plan = _plan(rng, room, path, seconds, _ahead_targets(rng, room), (2.0, 3.5), (50.0, 90.0))
    return Scene("walk_back", room, plan, path, exposure_drift=0.08)


def _closeup_targets(rng: np.random.Generator, room: Room) -> Targets:
    """Places all over the one painting, one look in four past its left or right edge (the
    picture then leaves the view in part); fixations near each place."""
    p = room.paintings[0]

    def targets(k: int, pos: Array) -> Target:  # noqa: ARG001
        u = float(rng.choice([-0.2, 1.2])) if k % 4 == 3 else float(rng.uniform(0.1, 0.9))
        v = float(rng.uniform(0.2, 0.8))

        def point() -> Array:
            du, dv = rng.normal(0, 0.06, 2)
            return painting_point(room, p, float(np.clip(u + du, -0.3, 1.3)),
                                  float(np.clip(v + dv, 0.05, 0.95)))

        return (0 if 0 <= u <= 1 else None), point, painting_point(room, p, u, v)

    return targets


def closeup(rng: np.random.Generator, seconds: float, seed: int) -> Scene:
    depth, h = 6.0, 3.2
    people = []
    t = 1.0
    while t < seconds:  # a passer-by every 4-7 s, 0.35 m in front of the picture
        leftwards = rng.random() < 0.5
        speed = float(rng.uniform(0.8, 1.2))
        direction = np.array([-1.0 if leftwards else 1.0, 0.0, 0.0])
        people.append(Person(np.array([8.5 if leftwards else -0.5, 0.0, depth - 0.35]), direction, speed,
                             t, t + 9.0 / speed, person_texture(rng, 200.0)))
        t += float(rng.uniform(4.0, 7.0))
    room = Room(8.0, depth, h, (_hang("coffee", 0, 4.0, 2.4, h),), tuple(people), seed)
    # a step nearer (0.7 m: the picture overflows the view) and away (2.0 m), from 1.3 m
    marks = [(0.0, 4.0, 1.3), (0.2, 3.9, 0.7), (0.45, 4.1, 0.7), (0.7, 4.2, 2.0), (1.0, 4.0, 1.3)]
    path = Path(np.array([f * seconds for f, _, _ in marks[:-1]] + [1e6]),
                np.array([[x, depth - d] for _, x, d in marks]))
    plan = _plan(rng, room, path, seconds, _closeup_targets(rng, room), (1.5, 3.0), (30.0, 60.0))
    return Scene("closeup", room, plan, path, exposure_drift=0.05)


SCENES: dict[str, Callable[[np.random.Generator, float, int], Scene]] = {
    "calm": calm, "fast": fast, "crowd": crowd, "walk": walk, "walk_back": walk_back,
    "closeup": closeup,
}


def scene_names() -> list[str]:
    """The names of the synthetic scenes, as ``gazemap synth --scene`` takes them."""
    return list(SCENES)


DEFAULT_SECONDS = {"calm": 20.0, "fast": 20.0, "crowd": 20.0, "walk": 64.0, "walk_back": 64.0,
                   "closeup": 20.0}


def build_scene(name: str, seconds: float | None, seed: int) -> tuple[Scene, float]:
    """The scene and the duration to render (the scene's default when None)."""
    rng = np.random.default_rng(seed)
    secs = float(seconds) if seconds is not None else DEFAULT_SECONDS[name]
    return SCENES[name](rng, secs, seed), secs

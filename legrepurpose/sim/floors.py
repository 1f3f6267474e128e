"""Floor models: what the robots of one `RobotGroup` stand on, behind one interface.

Each robot has its own square floor patch, far from the others, with its own
terrain (friction, planar tilt, random roughness). A floor model owns the
terrain, the patch's height samples and their triangles, and the bodies the
robots meet. `RobotGroup` calls it at fixed points only:

- `attach(i, body, design)` whenever robot i's body is (re)loaded;
- `build()` once, after all robots are loaded;
- `set_terrain(ids, rows, rng)` for new floors (episode resets);
- `before_substep(feet_world)` before every physics substep;
- `after_reset(ids, feet_world)` once robots were placed;
- `planes`, `height` and `foot_contacts` for geometry and contacts.

Two models (`FLOOR_MODELS`, chosen by `SimConfig.floor`):

- `BoxFloor` ("box", the default): a tilted box per robot, at the rough
  floor's mean height, for the body and legs, and for each foot a plate, a
  small static box whose top is the plane of the floor triangle under the
  foot, moved with it. A sphere on a box is the one contact Bullet finds
  ahead of the foot without merging errors, so no foot sinks 2 mm, rough or
  flat (docs/model.md).
- `HeightFieldFloor` ("height_field"): Bullet's triangles with PyBullet's
  contact defaults; fast feet sink up to 5 mm and, on rough floors, can fall
  through (a foot under a triangle meets nothing from below).

A third model is one more subclass here, one entry in `FLOOR_MODELS` and one in `config.FLOOR_CONTACTS`.
Numpy and pybullet only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .bullet import pb

if TYPE_CHECKING:
    from collections.abc import Callable

    from ..config import SimConfig
    from ..robot.design import Design

BOX_FLOOR_HALF_THICKNESS_M = 0.05
BODY_CONTACT_STIFFNESS_N_PER_M = 3e4
"""Box floors: the body's contacts are this spring, critically damped (0.15 mm sag under its weight)."""
PLATE_HALF_EXTENTS_M = (0.015, 0.015, 0.005)
"""A foot plate (box floors): 3 cm square, so that its foot, re-centred every `plate_recentre_m`, nears no edge."""
FOOT_LINKS = (1, 3, 5, 7)
"""PyBullet link indices of the four feet (the foot sliders' child links, URDF order FL, FR, RL, RR)."""
ROBOT_LINKS = range(-1, 8)
"""Every link of a robot: the body (-1), then thigh and foot of each leg."""
_FOOT_SET = frozenset(FOOT_LINKS)


def onto_normals(grad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals [k, 3] of planes with gradients dz/dx, dz/dy [k, 2], and the quaternions [k, 4] (x, y, z, w)
    of the rotations taking z onto them.

    The normal is (-gx, -gy, 1) / s; the rotation (z x n, 1 + z . n), normalised, is proportional to
    (gy, -gx, 0, 1 + s). Few numpy calls: foot plates use it every substep.
    """
    gx, gy = grad[:, 0], grad[:, 1]
    s = np.sqrt(1.0 + gx * gx + gy * gy)
    normal = np.stack([-gx, -gy, np.ones_like(s)], 1) / s[:, None]
    quat = np.stack([gy, -gx, np.zeros_like(s), 1.0 + s], 1)
    quat /= np.sqrt(gx * gx + gy * gy + (1.0 + s) ** 2)[:, None]
    return normal, quat


@dataclass
class Terrain:
    """Per-robot floor: friction, planar tilt and random roughness."""

    friction: np.ndarray
    """[n] floor friction coefficient (Bullet multiplies it with the foot's 1.0)."""
    slope: np.ndarray
    """[n, 2] floor gradient dz/dx, dz/dy (tilt)."""
    roughness_m: np.ndarray
    """[n] peak height of the random bumps."""

    @staticmethod
    def flat(n: int, friction: float = 0.8) -> Terrain:
        """Level, smooth floors."""
        return Terrain(np.full(n, friction), np.zeros((n, 2)), np.zeros(n))

    def normals(self) -> np.ndarray:
        """[n, 3] unit floor normals in the world frame."""
        return onto_normals(self.slope)[0]


class Floor:
    """The floor patches of one group's robots: terrain, height samples, triangles and floor bodies.

    The geometry (`planes`, `height`) is the same for every model: the
    height samples' triangles, which the height field is and the box floor's
    foot plates follow. Subclasses make the bodies and place what moves.
    """

    def __init__(self, client, cfg: SimConfig, origins: np.ndarray):
        self.c, self.cfg, self.origins = client, cfg, origins
        self.cid = client._client
        n = self.n = len(origins)
        self.robots = [-1] * n
        """Robot i's body id (set by `attach`)."""
        self.foot_radius = np.zeros(n)
        self.terrain = Terrain.flat(n)
        self.rows = int(round(cfg.floor_size_m / cfg.floor_cell_m)) + 1
        self.heights = np.stack([self._sample_heights(i, None) for i in range(n)])
        """[n, rows, rows] floor height samples (row = y, column = x), tilt and roughness: what `height` reads."""
        self._triangle_planes = np.empty((n, self.rows - 1, self.rows - 1, 2, 3))
        for i in range(n):
            self._update_triangle_planes(i)
        self.bodies: list[int] = []
        """[n] floor body of each robot (after `build`)."""
        self.shapes: list[int] = []

    # ----- the interface RobotGroup calls ----------------------------------------------------------
    def attach(self, i: int, body: int, design: Design) -> None:
        """Robot i's body was (re)loaded: record it (and set what the model needs on it)."""
        self.robots[i] = body
        self.foot_radius[i] = design.body.foot_radius_m

    def build(self) -> None:
        """Create every robot's floor body (after all robots are attached)."""
        self.bodies, self.shapes = map(list, zip(*[self._make(i) for i in range(self.n)]))

    def set_terrain(self, ids, terrain_rows: Terrain, rng: np.random.Generator) -> None:
        """Give robots `ids` new floors (friction, tilt, roughness)."""
        for k, i in enumerate(ids):
            self.terrain.friction[i] = terrain_rows.friction[k]
            self.terrain.slope[i] = terrain_rows.slope[k]
            self.terrain.roughness_m[i] = terrain_rows.roughness_m[k]
            self.heights[i] = self._sample_heights(i, rng)
            self._update_triangle_planes(i)
            self._move(i)
            self._apply_friction(i)

    def before_substep(self, feet_world: Callable[[], np.ndarray]) -> None:
        """Called before every physics substep with the group's foot kinematics (nothing moves by default)."""

    def after_reset(self, ids, feet_world: Callable[[], np.ndarray]) -> None:
        """Called once robots `ids` were placed (nothing to do by default)."""

    def foot_contacts(self, i: int) -> list[tuple]:
        """Bullet's contact points between robot i's feet and its floor."""
        return [p for p in self.c.getContactPoints(bodyA=self.robots[i], bodyB=self.bodies[i]) if p[3] in _FOOT_SET]

    # ----- geometry ---------------------------------------------------------------------------------
    def planes(self, ids, xy_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Height (m) [k] and gradient dz/dx, dz/dy [k, 2] of the floor under world points [k, 2] of robots ids [k].

        Each cell of the height samples is split along its (x+1, y)-(x, y+1)
        diagonal, which is how btHeightfieldTerrainShape cuts it (checked with
        rays to 1e-8 m); box floors' feet meet the same triangles on their plates.
        """
        ids = np.asarray(ids)
        rows, cell = self.rows, self.cfg.floor_cell_m
        uv = (np.asarray(xy_world, float) - self.origins[ids, :2]) / cell + (rows - 1) / 2
        uv = np.clip(uv, 0, rows - 1.001)
        j0 = uv.astype(int)  # uv >= 0: truncation is the floor
        t = uv - j0
        # Row = y, column = x; triangle 1 is the upper one (u + v > 1).
        coef = self._triangle_planes[ids, j0[:, 1], j0[:, 0], (t[:, 0] + t[:, 1] > 1).astype(int)]
        z = coef[:, 0] + coef[:, 1] * t[:, 0] + coef[:, 2] * t[:, 1]
        return z, coef[:, 1:] / cell

    def height(self, i: int, xy_world: np.ndarray) -> np.ndarray:
        """Floor height (m) under world points [k, 2] of robot i's patch (see `planes`)."""
        xy = np.asarray(xy_world, float)
        return self.planes(np.full(len(xy), i), xy)[0]

    def _sample_heights(self, i: int, rng: np.random.Generator | None) -> np.ndarray:
        """Height samples [rows, rows] (row = y, column = x) of robot i's floor: its tilt plus random bumps.

        Bumps are independent uniform heights in [0, roughness] at each sample,
        i.e. a rough floor with a `floor_cell_m` wavelength.
        """
        rows, cell = self.rows, self.cfg.floor_cell_m
        axis = (np.arange(rows) - (rows - 1) / 2) * cell
        x, y = np.meshgrid(axis, axis, indexing="xy")
        h = self.terrain.slope[i, 0] * x + self.terrain.slope[i, 1] * y
        if rng is not None and self.terrain.roughness_m[i] > 0:
            h = h + rng.uniform(0, self.terrain.roughness_m[i], h.shape)
        return h

    def _update_triangle_planes(self, i: int) -> None:
        """Robot i's plane of each floor triangle, z = c0 + cu u + cv v in cell units (u, v in [0, 1] from the
        cell's (x, y) corner), as [rows - 1, rows - 1, 2 (lower, upper), 3 (c0, cu, cv)]."""
        h = self.heights[i]
        a, b, c, d = h[:-1, :-1], h[:-1, 1:], h[1:, :-1], h[1:, 1:]  # corners (x, y), (x+1, y), (x, y+1), (x+1, y+1)
        lower = np.stack([a, b - a, c - a], -1)  # u + v <= 1: a + u (b - a) + v (c - a)
        upper = np.stack([b + c - d, d - c, d - b], -1)  # d + (1 - u)(c - d) + (1 - v)(b - d)
        self._triangle_planes[i] = np.stack([lower, upper], -2)

    # ----- what a model makes -----------------------------------------------------------------------
    def _make(self, i: int) -> tuple[int, int]:
        """Create robot i's floor body; returns (body id, shape id)."""
        raise NotImplementedError

    def _move(self, i: int) -> None:
        """Bring robot i's floor body to its new terrain."""
        raise NotImplementedError

    def _apply_friction(self, i: int) -> None:
        """Give robot i's floor its terrain friction."""
        self.c.changeDynamics(self.bodies[i], -1, lateralFriction=float(self.terrain.friction[i]))


class HeightFieldFloor(Floor):
    """Bullet's height field, one per robot, replaced in place when the terrain changes."""

    def _heightfield(self, h: np.ndarray, replace: int = -1) -> int:
        return self.c.createCollisionShape(
            pb.GEOM_HEIGHTFIELD, meshScale=[self.cfg.floor_cell_m, self.cfg.floor_cell_m, 1.0],
            heightfieldData=h.ravel().tolist(), numHeightfieldRows=self.rows, numHeightfieldColumns=self.rows,
            replaceHeightfieldIndex=replace,
        )

    def _position(self, i: int, h: np.ndarray) -> list[float]:
        # Bullet centres a height field vertically on the middle of its height range.
        return list(self.origins[i] + [0.0, 0.0, 0.5 * (h.max() + h.min())])

    def _make(self, i: int) -> tuple[int, int]:
        shape = self._heightfield(self.heights[i])
        floor = self.c.createMultiBody(0, shape, basePosition=self._position(i, self.heights[i]))
        self.c.changeDynamics(floor, -1, lateralFriction=float(self.terrain.friction[i]))
        return floor, shape

    def _move(self, i: int) -> None:
        h = self.heights[i]
        self._heightfield(h, replace=self.shapes[i])
        self.c.resetBasePositionAndOrientation(self.bodies[i], self._position(i, h), [0, 0, 0, 1])
        self._align(i)

    def _align(self, i: int) -> None:
        """Shift robot i's floor body so that its surface matches `height` (measured with rays).

        A replaced height field keeps the vertical centring of the one it
        replaced, so the body offset that fits new heights must be measured.
        """
        probes = self.origins[i, :2] + np.array([[1.5, 1.5], [-1.5, 1.5], [1.5, -1.5], [-1.5, -1.5]])
        hits = self.c.rayTestBatch([[x, y, 2.0] for x, y in probes], [[x, y, -2.0] for x, y in probes])
        for (x, y), hit in zip(probes, hits):
            if hit[0] == self.bodies[i]:
                shift = self.height(i, np.array([[x, y]]))[0] - hit[3][2]
                pos, orn = self.c.getBasePositionAndOrientation(self.bodies[i])
                self.c.resetBasePositionAndOrientation(self.bodies[i], [pos[0], pos[1], pos[2] + shift], orn)
                return


class BoxFloor(Floor):
    """A tilted box per robot for the body and legs, and a plate under each foot, tangent to the rough floor."""

    def __init__(self, client, cfg: SimConfig, origins: np.ndarray):
        super().__init__(client, cfg, origins)
        self.plates: np.ndarray | None = None
        """[n, 4] foot plate bodies (after `build`)."""
        self._plate_anchor = np.full((self.n, 4, 2), np.inf)
        """[n, 4, 2] where each plate was last put under its foot (x, y); inf: put it anew."""

    def attach(self, i: int, body: int, design: Design) -> None:
        """Also make the body's contacts a critically damped spring, and (once built) filter its collisions.

        Box-box contacts have no contact ahead of the body, and at contact ERP 0.8 a body falling onto its back
        rebounded at 0.6 of its impact speed: hence the spring.
        """
        super().attach(i, body, design)
        b = design.body
        reach = b.foot_half_length_m + b.foot_radius_m + self.cfg.plate_recentre_m
        if reach >= min(PLATE_HALF_EXTENTS_M[:2]):
            raise ValueError(f"design {design.name}: a foot reaching {reach - self.cfg.plate_recentre_m} m sideways, "
                             f"re-centred every {self.cfg.plate_recentre_m} m, would reach its plate's edge (allowed: "
                             f"foot reach + plate_recentre_m < {min(PLATE_HALF_EXTENTS_M[:2])} m)")
        k = BODY_CONTACT_STIFFNESS_N_PER_M
        self.c.changeDynamics(body, -1, contactStiffness=k, contactDamping=2.0 * np.sqrt(k * design.total_mass_kg))
        if self.plates is not None:
            self._filter(i)
            self._plate_anchor[i] = np.inf

    def build(self) -> None:
        """The boxes, then one plate per foot, parked under the floor until `before_substep` moves it."""
        super().build()
        shape = self.c.createCollisionShape(pb.GEOM_BOX, halfExtents=list(PLATE_HALF_EXTENTS_M))
        # Rigid bodies, not multibodies: static ones then cost Bullet's dynamics pipeline nothing (15 % faster).
        park = [(o + [0.0, 0.0, -1.0]).tolist() for o in self.origins]
        self.plates = np.array([[self.c.createMultiBody(0, shape, basePosition=p, useMaximalCoordinates=True)
                                 for _ in range(4)] for p in park])
        for i in range(self.n):
            self._filter(i)
            self._apply_friction(i)

    def _make(self, i: int) -> tuple[int, int]:
        half = 0.5 * self.cfg.floor_size_m
        shape = self.c.createCollisionShape(pb.GEOM_BOX, halfExtents=[half, half, BOX_FLOOR_HALF_THICKNESS_M])
        centre, quat = self._pose(i)
        floor = self.c.createMultiBody(0, shape, basePosition=centre, baseOrientation=quat)
        self.c.changeDynamics(floor, -1, lateralFriction=float(self.terrain.friction[i]))
        return floor, shape

    def _pose(self, i: int) -> tuple[list[float], list[float]]:
        """(centre, orientation) of robot i's box: normal to its tilt, top face through its origin raised by
        half the roughness (the mean height of the bumps, which the feet meet on their plates)."""
        (normal,), (quat,) = onto_normals(self.terrain.slope[i:i + 1])
        top = self.origins[i] + [0.0, 0.0, 0.5 * self.terrain.roughness_m[i]]
        return (top - BOX_FLOOR_HALF_THICKNESS_M * normal).tolist(), quat.tolist()

    def _move(self, i: int) -> None:
        self.c.resetBasePositionAndOrientation(self.bodies[i], *self._pose(i))
        self._plate_anchor[i] = np.inf

    def _filter(self, i: int) -> None:
        """Robot i's feet meet only their own plates, and its other links only the box floor.

        Collision filter groups and masks, a bit test in Bullet's broadphase (pair
        filters, a hash lookup for every overlap, made stepSimulation 25 % slower):
        body and legs are group 1, the floor group 2; foot k is group 4 << k and
        its plate 64 << k, each the other's mask.
        """
        b, c = self.robots[i], self.c
        c.setCollisionFilterGroupMask(self.bodies[i], -1, 2, 1)
        for link in ROBOT_LINKS:
            c.setCollisionFilterGroupMask(b, link, 1, 2)
        for k, foot in enumerate(FOOT_LINKS):
            c.setCollisionFilterGroupMask(b, foot, 4 << k, 64 << k)
            c.setCollisionFilterGroupMask(int(self.plates[i, k]), -1, 64 << k, 4 << k)

    def _apply_friction(self, i: int) -> None:
        """Give robot i's box and foot plates its terrain friction."""
        mu = float(self.terrain.friction[i])
        for body in [self.bodies[i], *self.plates[i].tolist()]:
            self.c.changeDynamics(body, -1, lateralFriction=mu)

    def before_substep(self, feet_world: Callable[[], np.ndarray]) -> None:
        """Move each foot's plate under it: its top the plane of the floor's triangle below the foot's centre.

        Only feet whose foot point is within `plate_reach_m` (plus the foot's radius) of the floor and more than
        `plate_recentre_m` (sideways) from where their plate was put are moved, so
        a standing foot keeps its plate and the plate never nears its edges. The
        plate is static (zero velocity), so friction acts as on a fixed floor; at
        a crease the plane continues the triangle under the foot, which is
        within recentre x the change of slope of the surface (0.6 mm on 1 cm
        roughness at the worst).
        """
        feet = feet_world()
        xy = feet[..., :2]
        moved = np.abs(xy - self._plate_anchor).max(-1) > self.cfg.plate_recentre_m
        if not np.count_nonzero(moved):
            return
        i, k = np.nonzero(moved)
        foot = feet[i, k]
        z, grad = self.planes(i, foot[:, :2])
        near = foot[:, 2] - z < self.cfg.plate_reach_m + self.foot_radius[i]
        if not np.count_nonzero(near):
            return
        i, k, foot, z = i[near], k[near], foot[near], z[near]
        normal, quat = onto_normals(grad[near])
        top = np.concatenate([foot[:, :2], z[:, None]], 1)
        centre = top - PLATE_HALF_EXTENTS_M[2] * normal
        self._plate_anchor[i, k] = foot[:, :2]
        reset, cid, plates = pb.resetBasePositionAndOrientation, self.cid, self.plates[i, k].tolist()
        for plate, c, q in zip(plates, centre.tolist(), quat.tolist()):
            reset(plate, c, q, physicsClientId=cid)

    def after_reset(self, ids, feet_world: Callable[[], np.ndarray]) -> None:
        """Put the plates of robots `ids` under their feet anew."""
        self._plate_anchor[ids] = np.inf
        self.before_substep(feet_world)

    def foot_contacts(self, i: int) -> list[tuple]:
        """Bullet's contact points between robot i's feet and their plates."""
        b, get = self.robots[i], self.c.getContactPoints
        return [p for k, plate in enumerate(self.plates[i].tolist())
                for p in get(bodyA=b, bodyB=plate, linkIndexA=FOOT_LINKS[k])]


FLOOR_MODELS: dict[str, type[Floor]] = {"box": BoxFloor, "height_field": HeightFieldFloor}
"""The floor models by `SimConfig.floor` name (`config.FLOOR_CONTACTS` holds the contact settings of each)."""

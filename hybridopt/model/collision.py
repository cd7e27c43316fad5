"""Self-collision of a robot's links, measured with coal on the URDF's collision geometry.

The RL consumer simulates link collisions, so a reference that passes one link through another cannot be tracked;
an optimizer that does not know about the links' volumes produces such references as soon as a step gets narrow or
an arm swings hard. This module answers, for one configuration or a whole gait, how close the robot comes to
itself and which two links are closest.

Pairs: every two links with collision geometry, except links rigidly attached to each other (one moving body),
links joined by a joint (adjacent; links without geometry in between, such as the G1's waist yaw and roll links,
are skipped when walking up the tree), and the pairs robot.yaml allows (``collision.allowed_pairs``).

Distances: coal's distance between the meshes themselves (a pinocchio ``GeometryModel`` built from the URDF).
Mesh-mesh distances cost a fraction of a millisecond each, so each configuration first bounds every pair from below
by bounding spheres and by convex hulls (coal's GJK on the hull of each mesh, which contains the mesh) and computes
the exact distance only where the bound could beat the closest pair found so far: the result is the exact minimum.
Where two meshes intersect, the clearance is minus the penetration depth: the deepest vertex of either mesh inside
the other, measured to the other's surface.
"""

from __future__ import annotations

import heapq
import warnings
from dataclasses import dataclass
from functools import cached_property

import coal
import numpy as np
import pinocchio as pin

from hybridopt.errors import ConfigError
from hybridopt.model.robot import Robot


@dataclass(frozen=True)
class Clearance:
    """The closest two links: their distance (m; negative where they penetrate, by that depth), their names and
    the node of a trajectory where it happens (-1 for a single configuration)."""

    distance: float
    links: tuple[str, str]
    node: int = -1

    @property
    def pair(self) -> str:
        return f"{self.links[0]}/{self.links[1]}"


def build_geometry_model(robot: Robot) -> pin.GeometryModel:
    """The URDF's collision geometry, attached to the robot's own Pinocchio model, with coal shapes underneath."""
    with warnings.catch_warnings():  # pinocchio warns when package_dirs are given beside a None geometry model
        warnings.simplefilter("ignore", UserWarning)
        return pin.buildGeomFromUrdf(
            robot.model, str(robot.spec.urdf), pin.COLLISION, None, [str(p) for p in robot.spec.package_dirs]
        )


class SelfCollision:
    """Link-to-link clearance of a robot. Build once per robot (meshes are loaded and their hulls computed)."""

    def __init__(self, robot: Robot):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.geometry = build_geometry_model(robot)
        self.geometry_data = pin.GeometryData(self.geometry)
        objects = list(self.geometry.geometryObjects)
        self.links = [self.model.frames[g.parentFrame].name for g in objects]
        self.bodies = [int(g.parentJoint) for g in objects]
        self.shapes = [g.geometry for g in objects]
        self._mesh_files = [(g.meshPath, np.array(g.meshScale, float)) for g in objects]
        self.hulls = [self._hull(s) for s in self.shapes]
        centers, radii = [], []
        for shape in self.shapes:
            shape.computeLocalAABB()
            centers.append(np.array(shape.aabb_center, float))
            radii.append(float(shape.aabb_radius))
        self._centers, self._radii = np.array(centers).reshape(-1, 3), np.array(radii)
        self.link_pairs = self._link_pairs()
        pairs = [
            (i, j)
            for i in range(len(objects))
            for j in range(i + 1, len(objects))
            if tuple(sorted((self.links[i], self.links[j]))) in self.link_pairs
        ]
        self._first = np.array([p[0] for p in pairs], int)
        self._second = np.array([p[1] for p in pairs], int)
        self._meshes: dict[int, object] = {}

    # ------------------------------------------------------------------------------------------ set-up
    @staticmethod
    def _hull(shape: coal.CollisionGeometry) -> coal.CollisionGeometry:
        """The convex hull of a mesh (a primitive is its own): a convex shape GJK measures exactly, containing the
        mesh, so its distance bounds the mesh's from below. (``buildConvexRepresentation`` would take the mesh's
        own triangles as the hull's faces, which is wrong for a non-convex mesh.)"""
        if isinstance(shape, coal.BVHModelBase):
            shape.buildConvexHull(False, "Qt")
            return shape.convex
        return shape

    def _geometric_parent(self, body: int, with_geometry: set[int]) -> int:
        """The nearest ancestor of joint ``body`` that carries collision geometry (0: the universe)."""
        parent = int(self.model.parents[body])
        while parent > 0 and parent not in with_geometry:
            parent = int(self.model.parents[parent])
        return parent

    def _link_pairs(self) -> set[tuple[str, str]]:
        """Sorted link-name pairs to check: all but rigidly attached, adjacent and allowed ones."""
        spec = self.robot.spec
        body_of = dict(zip(self.links, self.bodies, strict=True))
        with_geometry = set(self.bodies)
        parent = {b: self._geometric_parent(b, with_geometry) for b in with_geometry}
        allowed = set()
        for k, (a, b) in enumerate(spec.collision.allowed_pairs):
            for name in (a, b):
                if name not in body_of:
                    raise ConfigError(
                        spec.file,
                        f"collision.allowed_pairs[{k}]",
                        f"link {name!r} has no collision geometry in {spec.urdf.name}",
                    )
            allowed.add(tuple(sorted((a, b))))
        names = sorted(body_of)
        out = set()
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                ja, jb = body_of[a], body_of[b]
                if ja == jb or parent[ja] == jb or parent[jb] == ja or (a, b) in allowed:
                    continue
                out.add((a, b))
        return out

    # ---------------------------------------------------------------------------------------- queries
    def _placements(self, q: np.ndarray) -> list[pin.SE3]:
        pin.updateGeometryPlacements(self.model, self.data, self.geometry, self.geometry_data, np.asarray(q, float))
        return list(self.geometry_data.oMg)

    def _distance(self, i: int, j: int, placements: list[pin.SE3]) -> float:
        """Exact signed distance of geometries i and j."""
        hull = _coal_distance(self.hulls[i], placements[i], self.hulls[j], placements[j])
        return self._exact(i, j, placements, hull)

    def _exact(self, i: int, j: int, placements: list[pin.SE3], hull: float) -> float:
        """Exact signed distance of geometries i and j, given their hulls' distance ``hull``."""
        meshes = [isinstance(self.shapes[k], coal.BVHModelBase) for k in (i, j)]
        if not any(meshes):
            return hull  # two convex primitives: GJK (EPA where they overlap) is exact
        distance = _coal_distance(self.shapes[i], placements[i], self.shapes[j], placements[j])
        if distance > 0:
            return distance
        return -self._penetration(i, j, placements)

    def _mesh(self, k: int):
        """Geometry ``k`` as a trimesh (in its own frame): for inside tests, only where two links intersect."""
        if k not in self._meshes:
            import trimesh

            shape = self.shapes[k]
            if isinstance(shape, coal.BVHModelBase):
                path, scale = self._mesh_files[k]
                mesh = trimesh.load(path, force="mesh")
                mesh.apply_transform(np.diag([*scale, 1.0]))
            elif isinstance(shape, coal.Sphere):
                mesh = trimesh.creation.icosphere(subdivisions=3, radius=shape.radius)
            elif isinstance(shape, coal.Cylinder):
                mesh = trimesh.creation.cylinder(radius=shape.radius, height=2 * shape.halfLength, sections=48)
            elif isinstance(shape, coal.Capsule):
                mesh = trimesh.creation.capsule(height=2 * shape.halfLength, radius=shape.radius)
            elif isinstance(shape, coal.Box):
                mesh = trimesh.creation.box(extents=2 * np.asarray(shape.halfSide))
            else:
                raise NotImplementedError(f"collision geometry {type(shape).__name__} of link {self.links[k]!r}")
            self._meshes[k] = mesh
        return self._meshes[k]

    def _penetration(self, i: int, j: int, placements: list[pin.SE3]) -> float:
        """How deep the intersecting geometries i and j penetrate: the deepest vertex of either inside the other."""
        import trimesh

        depth = 0.0
        for a, b in ((i, j), (j, i)):
            rel = placements[b].actInv(placements[a])
            points = self._mesh(a).vertices @ rel.rotation.T + rel.translation
            target = self._mesh(b)
            lo, hi = target.bounds
            near = points[np.all((points >= lo) & (points <= hi), axis=1)]
            if not len(near):
                continue
            inside = near[target.contains(near)]
            if len(inside):
                _, distance, _ = trimesh.proximity.closest_point(target, inside)
                depth = max(depth, float(distance.max()))
        return depth

    def clearance(self, q: np.ndarray) -> Clearance:
        """The closest pair of checked links at configuration ``q`` and their exact (signed) distance."""
        return self._closest(q, np.inf) or Clearance(np.inf, ("", ""))

    def _closest(self, q: np.ndarray, bound: float) -> Clearance | None:
        """The closest pair at ``q`` if it is closer than ``bound``, else None. Best-first over the pairs: bounding
        spheres order the hull distances, hull distances order the exact ones, and each search stops once its
        next lower bound reaches the closest distance found (or ``bound``)."""
        placements = self._placements(q)
        if not len(self._first):
            return None
        rotations = np.array([p.rotation for p in placements])
        translations = np.array([p.translation for p in placements])
        centers = np.einsum("kij,kj->ki", rotations, self._centers) + translations
        gap = np.linalg.norm(centers[self._first] - centers[self._second], axis=1)
        lower = gap - self._radii[self._first] - self._radii[self._second]
        order = np.argsort(lower)
        best, best_pair = bound, None
        hulls: list[tuple[float, int]] = []  # a heap of (hull distance, pair)
        n = 0
        while True:
            next_sphere = float(lower[order[n]]) if n < len(order) else np.inf
            if hulls and hulls[0][0] <= next_sphere:
                hull, p = heapq.heappop(hulls)
                if hull >= best:
                    break
                i, j = int(self._first[p]), int(self._second[p])
                distance = self._exact(i, j, placements, hull)
                if distance < best:
                    best, best_pair = distance, (i, j)
            else:
                if next_sphere >= best:
                    break
                p = int(order[n])
                n += 1
                i, j = int(self._first[p]), int(self._second[p])
                heapq.heappush(hulls, (_coal_distance(self.hulls[i], placements[i], self.hulls[j], placements[j]), p))
        if best_pair is None:
            return None
        return Clearance(float(best), (self.links[best_pair[0]], self.links[best_pair[1]]))

    def trajectory_clearance(self, qs: np.ndarray) -> Clearance:
        """The smallest :meth:`clearance` over the rows of ``qs`` (one configuration per node), with its node."""
        worst = Clearance(np.inf, ("", ""))
        for k, q in enumerate(qs):
            c = self._closest(q, worst.distance)
            if c is not None:
                worst = Clearance(c.distance, c.links, k)
        return worst

    def link_distance(self, q: np.ndarray, a: str, b: str) -> float:
        """The exact signed distance of links ``a`` and ``b`` (any two links with geometry, checked or not)."""
        placements = self._placements(q)
        first = [k for k, n in enumerate(self.links) if n == a]
        second = [k for k, n in enumerate(self.links) if n == b]
        if not first or not second:
            raise KeyError(f"link {a if not first else b!r} has no collision geometry")
        return min(self._distance(i, j, placements) for i in first for j in second)

    @cached_property
    def checked_links(self) -> list[str]:
        return sorted({n for pair in self.link_pairs for n in pair})


def _coal_distance(a, Ma: pin.SE3, b, Mb: pin.SE3) -> float:
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    return float(
        coal.distance(
            a,
            coal.Transform3s(Ma.rotation, Ma.translation),
            b,
            coal.Transform3s(Mb.rotation, Mb.translation),
            request,
            result,
        )
    )

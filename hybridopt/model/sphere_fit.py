"""A few spheres per link that cover its collision mesh: what the optimizer's clearance constraints measure.

Mesh distances are not smooth functions of the configuration (the closest features jump from triangle to
triangle), so an NLP cannot constrain them; the distance between two sphere centres is smooth, and its square is
smooth everywhere (no square root at zero). Each link is covered by spheres centred on its principal axis (the
axis of least inertia of the mesh's volume, from coal): the mesh is cut into slabs across that axis, each triangle
belongs to the slab of its centroid, and each slab's sphere is centred on its triangles' bounding box and reaches
their farthest vertex. A sphere contains every triangle whose three vertices it contains, so the spheres cover the
whole surface: links whose spheres keep apart by a margin keep their meshes apart by at least as much.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np

from hybridopt.model.collision import build_geometry_model
from hybridopt.model.robot import Robot


@dataclass(frozen=True)
class LinkSpheres:
    """Spheres fixed to a link: centres [n, 3] in the link's frame (m) and radii [n] (m)."""

    link: str
    centers: np.ndarray
    radii: np.ndarray


class LinkGeometryError(KeyError):
    """A link named for clearance constraints has no collision mesh to fit spheres to."""


def _link_objects(robot: Robot, link: str, geometry) -> list:
    objects = [g for g in geometry.geometryObjects if robot.model.frames[g.parentFrame].name == link]
    if not objects:
        raise LinkGeometryError(f"link {link!r} has no collision mesh")
    return objects


def link_triangles(robot: Robot, link: str, geometry=None) -> np.ndarray:
    """The triangles [n, 3, 3] of ``link``'s collision meshes, in the link's frame (its primitive spheres are not
    triangles: :func:`fit_spheres` keeps them as they are)."""
    geometry = geometry if geometry is not None else build_geometry_model(robot)
    model = robot.model
    triangles = []
    for g in _link_objects(robot, link, geometry):
        shape = g.geometry
        if isinstance(shape, coal.Sphere):
            continue
        if not isinstance(shape, coal.BVHModelBase):
            raise LinkGeometryError(f"link {link!r}: collision geometry {type(shape).__name__} is not a mesh")
        link_from_geometry = model.frames[g.parentFrame].placement.actInv(g.placement)
        vertices = np.asarray(shape.vertices()) @ link_from_geometry.rotation.T + link_from_geometry.translation
        faces = np.array([[t[0], t[1], t[2]] for t in (shape.tri_indices(i) for i in range(shape.num_tris))])
        triangles.append(vertices[faces])
    return np.concatenate(triangles) if triangles else np.zeros((0, 3, 3))


def _principal_axis(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(origin, unit axis) of least inertia of the mesh, computed by coal from its volume."""
    vertices = triangles.reshape(-1, 3)
    mesh = coal.BVHModelOBBRSS()
    mesh.beginModel(len(triangles), len(vertices))
    mesh.addVertices(vertices)
    mesh.addTriangles(np.arange(len(vertices)).reshape(-1, 3))
    mesh.endModel()
    com = np.asarray(mesh.computeCOM(), float)
    inertia = np.asarray(mesh.computeMomentofInertiaRelatedToCOM(), float)
    if not np.all(np.isfinite(inertia)) or abs(np.trace(inertia)) < 1e-18:  # an open or flat mesh: the vertices
        centred = vertices - vertices.mean(axis=0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        return vertices.mean(axis=0), vt[0]
    values, vectors = np.linalg.eigh(inertia)
    return com, vectors[:, int(np.argmin(np.abs(values)))]


def fit_spheres(robot: Robot, link: str, count: int = 3, geometry=None) -> LinkSpheres:
    """``count`` spheres covering ``link``'s collision mesh (see the module docstring); spheres the URDF itself
    gives the link (such as the G1's sole spheres) are kept as they are."""
    geometry = geometry if geometry is not None else build_geometry_model(robot)
    centers, radii = [], []
    for g in _link_objects(robot, link, geometry):
        if isinstance(g.geometry, coal.Sphere):
            placement = robot.model.frames[g.parentFrame].placement.actInv(g.placement)
            centers.append(placement.translation.copy())
            radii.append(float(g.geometry.radius))
    triangles = link_triangles(robot, link, geometry)
    if not len(triangles):
        return LinkSpheres(link, np.array(centers), np.array(radii))
    origin, axis = _principal_axis(triangles)
    along = (triangles.mean(axis=1) - origin) @ axis
    edges = np.linspace(along.min(), along.max(), count + 1)
    slab = np.clip(np.searchsorted(edges, along, side="right") - 1, 0, count - 1)
    for s in range(count):
        points = triangles[slab == s].reshape(-1, 3)
        if not len(points):
            continue
        center = 0.5 * (points.min(axis=0) + points.max(axis=0))
        centers.append(center)
        radii.append(float(np.linalg.norm(points - center, axis=1).max()))
    return LinkSpheres(link, np.array(centers), np.array(radii))


def uncovered_distance(spheres: LinkSpheres, points: np.ndarray) -> float:
    """How far the worst of ``points`` (link frame) lies outside every sphere (<= 0: all covered)."""
    gaps = np.linalg.norm(points[:, None, :] - spheres.centers[None], axis=2) - spheres.radii[None]
    return float(gaps.min(axis=1).max())

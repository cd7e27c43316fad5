"""Body collision geometry of the simulation model: capsules fitted to the link meshes, the meshes dropped.

The G1's URDF collides with its visual meshes (85 k vertices, 24 meshes). Compiled, they make an MjModel of 34 MB,
most of it the meshes and their bounding-volume trees. Randomized physics needs one model per environment, so a
64-environment process peaked at 2.7 GB (0.6 GB now), and a few thousand environments would not fit in memory.
Away from the feet, contacts serve one purpose here: noticing that a fallen robot touches the ground. MuJoCo fits
a primitive to a mesh itself (a geom of a primitive type that names a mesh takes the mesh's equivalent-inertia
size and frame), so each link mesh becomes that capsule and, once fitted, the meshes leave the model: 75 kB per
model. 64 environments' physics then ran in 6.0 ms per policy step instead of 9.3 ms (per-environment copies, one
thread): the batch's models fit in the caches.

Over every node of the shipped G1 library the capsules' least floor distance is within 1.9 cm of the meshes',
except the knee link's (8.1 cm against 2.6 cm: its mesh reaches down the shin); the closest capsule, an ankle
link's, stays 2.3 cm off the floor. The foot spheres are untouched. Videos are rendered with the meshes
(:meth:`rl_consumer.task.Task.render_model`).
"""

from __future__ import annotations

import mujoco
import numpy as np

_MESH = mujoco.mjtGeom.mjGEOM_MESH


def replace_meshes_by_capsules(spec: mujoco.MjSpec) -> int:
    """Turn every mesh geom of `spec` into MuJoCo's fitted capsule, with explicit size and pose, and delete the
    meshes; returns how many geoms changed. Masses and inertias come from the URDF's inertials, not the geoms,
    so the dynamics are unchanged."""
    geoms = [g for g in spec.geoms if g.type == _MESH]
    if not geoms:
        return 0
    for g in geoms:  # a pose given other than as pos + quat would be applied twice below
        if g.frame is not None or g.alt.type != mujoco.mjtOrientation.mjORIENTATION_QUAT:
            raise ValueError(f"mesh geom {g.name or g.meshname!r} of body {g.parent.name!r}: pose not pos + quat")
    # The compiler fuses bodies welded by fixed joints, so a geom's compiled pose is in the frame of the body it
    # was fused into: a site at the origin of each geom's own body gives that body's pose in the compiled one
    markers: dict[str, mujoco.MjsSite] = {}
    geom_marker = []
    for g in geoms:
        body = g.parent.name
        if body not in markers:
            markers[body] = g.parent.add_site(name=f"_capsule_fit_{len(markers)}")
        geom_marker.append((g, markers[body]))
        g.type = mujoco.mjtGeom.mjGEOM_CAPSULE  # still naming its mesh: the compiler fits the capsule to it
    fitted = spec.compile()
    for g, marker in geom_marker:
        site, i = marker.id, g.id
        if i < 0:
            raise RuntimeError(f"mesh geom {g.meshname!r} of body {g.parent.name!r} is not in the compiled model")
        body_pos, body_quat = np.zeros(3), np.zeros(4)
        mujoco.mju_negPose(body_pos, body_quat, fitted.site_pos[site], fitted.site_quat[site])
        pos, quat = np.zeros(3), np.zeros(4)
        mujoco.mju_mulPose(pos, quat, body_pos, body_quat, fitted.geom_pos[i], fitted.geom_quat[i])
        g.size, g.pos, g.quat, g.meshname = fitted.geom_size[i].copy(), pos, quat, ""
    for element in [*markers.values(), *spec.meshes]:
        spec.delete(element)
    return len(geoms)

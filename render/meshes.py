"""pyrender meshes of what robots carry: code quads, face panels, the prism, the body.

Codes are textured at one texel per code cell with nearest filtering (no
mip-map blur); cell edges are then exact in the image whatever the distance.
Each face panel is a white frame around the code square, sharing its corner
vertices, so nothing overlaps and nothing z-fights.

Meshes and textures bind to the OpenGL context that first draws them, so these
builders are not cached here: each :class:`~fidtrack.render.renderer.SceneRenderer`
caches its own.
"""

from __future__ import annotations

import math

import numpy as np

from fidtrack.markers.families import get_family
from fidtrack.markers.structure import StructureSpec

from .platform import import_pyrender

_NEAREST = 9728
_CLAMP = 33071


def _material(color=(1.0, 1.0, 1.0), texture=None, roughness: float = 1.0):
    pr = import_pyrender()
    kw = dict(baseColorFactor=(*color, 1.0), metallicFactor=0.0, roughnessFactor=float(roughness), doubleSided=True)
    if texture is not None:
        kw["baseColorTexture"] = texture
    return pr.MetallicRoughnessMaterial(**kw)


def _code_texture(family: str, marker_id: int):
    pr = import_pyrender()
    code = get_family(family).code_image(marker_id, 1)
    rgba = np.dstack([code, code, code, np.full_like(code, 255)])
    sampler = pr.Sampler(magFilter=_NEAREST, minFilter=_NEAREST, wrapS=_CLAMP, wrapT=_CLAMP)
    return pr.Texture(source=rgba, source_channels="RGBA", sampler=sampler)


def code_primitive(corners: np.ndarray, normal: np.ndarray, family: str, marker_id: int, roughness: float = 1.0):
    """Textured quad on 4 corners (TL, TR, BR, BL) showing the code upright."""
    pr = import_pyrender()
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], float)  # pyrender flips rows: image row 0 -> t = 1
    return pr.Primitive(positions=np.asarray(corners, np.float32), normals=np.tile(normal, (4, 1)).astype(np.float32),
                        texcoord_0=uv.astype(np.float32), indices=np.array([[0, 1, 2], [0, 2, 3]], np.uint32),
                        material=_material(texture=_code_texture(family, marker_id), roughness=roughness))


def frame_primitive(outer: np.ndarray, inner: np.ndarray, normal: np.ndarray, color=(1.0, 1.0, 1.0),
                    roughness: float = 1.0):
    """A flat frame between an outer and an inner quad (both TL, TR, BR, BL)."""
    pr = import_pyrender()
    pos = np.vstack([outer, inner]).astype(np.float32)  # 0-3 outer, 4-7 inner
    idx = []
    for a in range(4):
        b = (a + 1) % 4
        idx += [[a, b, 4 + b], [a, 4 + b, 4 + a]]
    return pr.Primitive(positions=pos, normals=np.tile(normal, (8, 1)).astype(np.float32),
                        indices=np.array(idx, np.uint32), material=_material(color, roughness=roughness))


def face_primitives(spec: StructureSpec, robot_id: int, face_index: int, roughness: float = 1.0):
    """A face's code and its white frame; ``roughness`` < 1: a glossy (laminated) face with a specular lobe."""
    n = spec.face_normal(face_index)
    code = spec.code_corners(face_index)
    return [code_primitive(code, n, spec.family, spec.marker_id(robot_id, face_index), roughness),
            frame_primitive(spec.face_corners(face_index), code, n, roughness=roughness)]


def robot_mesh(spec: StructureSpec, robot_id: int, body_color=(0.25, 0.27, 0.3), face_roughness: float = 1.0):
    """One mesh: body box, grey prism (1 mm inside the faces), and the populated face panels (``face_roughness``:
    the faces' material, 1 matte paper, lower a laminated, glossy one)."""
    import trimesh

    pr = import_pyrender()
    prims = []
    for f in range(spec.faces_per_robot):
        prims += face_primitives(spec, robot_id, f, face_roughness)
    R = spec.face_width / (2 * math.sin(math.pi / spec.sides)) - 0.001 / math.cos(math.pi / spec.sides)
    prism = trimesh.creation.cylinder(radius=R, height=spec.face_height, sections=spec.sides)
    prism.apply_transform(trimesh.transformations.rotation_matrix(math.pi / spec.sides, (0, 0, 1)))
    prism.apply_translation((0, 0, spec.center_height))
    prism.visual.face_colors = (150, 150, 150, 255)
    prims += pr.Mesh.from_trimesh(prism, material=_material((0.55, 0.55, 0.55)), smooth=False).primitives
    bottom = spec.center_height - spec.face_height / 2
    depth = 2 * spec.apothem * 0.9
    h = max(bottom - 0.02, 0.01)
    body = trimesh.creation.box(extents=(depth, depth * 0.85, h))
    body.apply_translation((0, 0, 0.02 + h / 2))
    prims += pr.Mesh.from_trimesh(body, material=_material(body_color), smooth=False).primitives
    return pr.Mesh(primitives=prims)


def box_mesh(extents: tuple, color: tuple):
    import trimesh

    pr = import_pyrender()
    return pr.Mesh.from_trimesh(trimesh.creation.box(extents=extents), material=_material(color), smooth=False)


def loose_marker_mesh(family: str, marker_id: int, code_size: float, card_size: float):
    """A card in its own frame (x right, y down, z into the card), code centred."""
    pr = import_pyrender()
    s, c = code_size / 2, card_size / 2
    sq = lambda h: np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], float)
    n = np.array([0.0, 0.0, -1.0])
    return pr.Mesh(primitives=[code_primitive(sq(s), n, family, marker_id), frame_primitive(sq(c), sq(s), n)])


def ground_mesh(color: tuple, size: float = 40.0):
    pr = import_pyrender()
    h = size / 2
    pos = np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], np.float32)
    prim = pr.Primitive(positions=pos, normals=np.tile([0, 0, 1.0], (4, 1)).astype(np.float32),
                        indices=np.array([[0, 1, 2], [0, 2, 3]], np.uint32), material=_material(color))
    return pr.Mesh(primitives=[prim])

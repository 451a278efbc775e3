"""Read scan and body meshes (OBJ + .mtl/texture, PLY, GLB) into numpy arrays, without "fixing" them.

trimesh parses the geometry with process=False (no merging, no removal of degenerate faces) so what we
validate and inspect is what the file holds. OBJ textures are found by reading the .mtl's `map_Kd` here
rather than through trimesh, so a missing or unreadable texture is an error naming that file instead of
a silently untextured mesh.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image, UnidentifiedImageError

from datagen.errors import InputError
from datagen.subjects.record import ScanMesh

MESH_SUFFIXES = (".obj", ".ply", ".glb")

# trimesh logs (and then ignores) problems we report ourselves as InputError.
logging.getLogger("trimesh").setLevel(logging.ERROR)


def require_file(path: Path, what: str) -> Path:
    if not path.exists():
        raise InputError(f"{what} not found", path)
    if not path.is_file():
        raise InputError(f"{what} is not a file", path)
    return path


def read_scan(path: str | Path, texture: str | Path | None = None) -> tuple[ScanMesh, Path | None]:
    """The scan, and the texture file it uses (None for an embedded texture, vertex colours or none).

    `texture` overrides the texture an OBJ's .mtl names (the generic manifest's `scan.texture`).
    """
    path = Path(path)
    mesh = _load_trimesh(path, "scan mesh", maintain_order=False)
    vertices, faces = _geometry(mesh)
    uv = _uv(mesh, len(vertices))
    is_obj = path.suffix.lower() == ".obj"
    texture_file = Path(texture) if texture is not None else None
    what = "texture (scan.texture)"
    if texture_file is None and is_obj:
        texture_file, what = obj_texture_path(path), f"texture (referenced by {path.name}'s material)"
    image: np.ndarray | None = None
    if texture_file is not None:
        image = read_texture(texture_file, what)
    elif uv is not None and path.suffix.lower() == ".glb" and (embedded := _embedded_texture(mesh)) is not None:
        # Only GLB embeds its texture; for OBJ/PLY without a texture file trimesh invents a 2x2 default image.
        image = _as_rgb(embedded, path)
    colors = None
    if image is None and getattr(mesh.visual, "kind", None) == "vertex":
        colors = np.asarray(mesh.visual.vertex_colors, dtype=np.uint8)[:, :3].copy()
    return ScanMesh(vertices=vertices, faces=faces, uv=uv, texture=image, vertex_colors=colors), texture_file


def read_mesh_geometry(path: str | Path, what: str = "body mesh") -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces only, in the file's vertex order (a body mesh's rows must match its model's)."""
    path = Path(path)
    return _geometry(_load_trimesh(path, what, maintain_order=True))


def read_texture(path: Path, what: str = "texture") -> np.ndarray:
    """An (H, W, 3) uint8 sRGB image; alpha is dropped, grey is expanded."""
    require_file(path, what)
    try:
        with Image.open(path) as im:
            im.load()
            return _as_rgb(im, path)
    except (UnidentifiedImageError, OSError, ValueError) as e:
        raise InputError(f"{what} cannot be read as an image ({e})", path) from None


def read_label_image(path: Path, what: str = "regions image") -> np.ndarray:
    """An (H, W) uint8 label image (regions.png)."""
    require_file(path, what)
    try:
        with Image.open(path) as im:
            im.load()
            if im.mode not in ("L", "P", "I", "I;16"):
                raise InputError(f"{what} must be a single-channel label image, not mode {im.mode}", path)
            labels = np.asarray(im)
    except (UnidentifiedImageError, OSError, ValueError) as e:
        raise InputError(f"{what} cannot be read as an image ({e})", path) from None
    if labels.max(initial=0) > 255:
        raise InputError(f"{what} has labels above 255", path)
    return labels.astype(np.uint8)


def obj_texture_path(obj_path: Path) -> Path | None:
    """The texture an OBJ's material uses (`mtllib` -> `map_Kd`), or None when it names no material.

    Raises InputError when the .mtl is missing or the used materials name more than one texture.
    """
    text = obj_path.read_bytes()
    libraries = _directives(text, b"mtllib")
    used = set(_directives(text, b"usemtl"))
    textures: dict[str, Path] = {}
    for name in libraries:
        mtl = obj_path.parent / name
        require_file(mtl, f"material file (mtllib of {obj_path.name})")
        for material, tex in _mtl_textures(mtl).items():
            if not used or material in used:
                textures[material] = (mtl.parent / tex)
    distinct = sorted({str(p) for p in textures.values()})
    if len(distinct) > 1:
        raise InputError(f"uses {len(distinct)} textures ({', '.join(Path(p).name for p in distinct)}); "
                         "only one texture per scan is supported", obj_path)
    return Path(distinct[0]) if distinct else None


def _directives(text: bytes, keyword: bytes) -> list[str]:
    """The arguments of every line starting with `keyword` (bytes.find: a regex over a 100 MB OBJ is slow)."""
    found = []
    at = text.find(keyword)
    while at >= 0:
        end = text.find(b"\n", at)
        line = text[at:end if end >= 0 else len(text)]
        if (at == 0 or text[at - 1:at] in b"\r\n") and line[len(keyword):len(keyword) + 1] in (b" ", b"\t"):
            found.append(line[len(keyword):].decode("utf-8", "replace").strip())
        at = text.find(keyword, at + 1)
    return found


def _mtl_textures(mtl: Path) -> dict[str, str]:
    textures: dict[str, str] = {}
    material = None
    for line in mtl.read_text(errors="replace").splitlines():
        parts = line.strip().split()
        if not parts:
            continue
        if parts[0] == "newmtl" and len(parts) > 1:
            material = " ".join(parts[1:])
        elif parts[0] == "map_Kd" and len(parts) > 1 and material is not None:
            textures[material] = parts[-1]  # options (-s, -o, ...) come before the file name
    return textures


def _load_trimesh(path: Path, what: str, maintain_order: bool) -> trimesh.Trimesh:
    require_file(path, what)
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise InputError(f"{what} has unsupported format '{suffix}' (use {', '.join(MESH_SUFFIXES)})", path)
    options = {"skip_materials": True, "maintain_order": maintain_order} if suffix == ".obj" else {}
    try:
        loaded = trimesh.load(str(path), process=False, **options)
        if isinstance(loaded, trimesh.Scene):
            if not loaded.geometry:
                raise InputError(f"{what} is empty (no faces)", path)
            loaded = loaded.to_geometry()  # applies the node transforms (GLB nodes carry them)
    except InputError:
        raise
    except IndexError:
        raise InputError(f"{what} has face indices out of range (a face names a vertex the file lacks)", path) from None
    except Exception as e:  # trimesh raises many types for malformed files; all mean "cannot read"
        raise InputError(f"{what} cannot be read ({type(e).__name__}: {e})", path) from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise InputError(f"{what} is empty (no faces)", path)
    return loaded


def _geometry(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    vertices = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3).copy()
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3).copy()
    return vertices, faces


def _uv(mesh: trimesh.Trimesh, n_vertices: int) -> np.ndarray | None:
    uv = getattr(mesh.visual, "uv", None)
    if uv is None or len(uv) != n_vertices:
        return None
    return np.asarray(uv, dtype=np.float64)[:, :2].copy()


def _embedded_texture(mesh: trimesh.Trimesh):
    material = getattr(mesh.visual, "material", None)
    return getattr(material, "baseColorTexture", None)  # glTF's PBR base colour


def _as_rgb(image, path: Path) -> np.ndarray:
    if not isinstance(image, Image.Image):
        raise InputError("texture is not an image", path)
    if image.mode in ("I", "I;16", "F"):  # 16-bit grey: scale to 8 bits before expanding to RGB
        image = Image.fromarray((np.asarray(image, dtype=np.float64) / 256.0).clip(0, 255).astype(np.uint8))
    return np.asarray(image.convert("RGB"), dtype=np.uint8).copy()

"""Read scan and body meshes (OBJ + .mtl/texture, PLY, GLB) into numpy arrays, without "fixing" them.

trimesh parses the geometry with process=False (no merging, no removal of degenerate faces) so what we
validate and inspect is what the file holds. OBJ textures are found by reading the .mtl's `map_Kd` here
rather than through trimesh, so a missing or unreadable texture is an error naming that file instead of
a silently untextured mesh. trimesh also reads a cut-off OBJ or ASCII PLY without complaint, so those are
checked here (`check_obj_complete`, `check_ply_complete`).
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image, UnidentifiedImageError

from datagen.core.errors import InputError
from datagen.subjects.confine import Confinement
from datagen.subjects.record import ScanMesh

MESH_SUFFIXES = (".obj", ".ply", ".glb")
# An OBJ cut off in its face list leaves the vertices that only the lost faces used on no face at all, while
# exporters write every vertex into some face: more unused vertices than this fraction means truncated.
MAX_UNUSED_OBJ_VERTICES = 0.01
_FACE_LINES_PER_CHUNK = 100_000

# trimesh logs (and then ignores) problems we report ourselves as InputError.
logging.getLogger("trimesh").setLevel(logging.ERROR)


def require_file(path: Path, what: str) -> Path:
    if not path.exists():
        raise InputError(f"{what} not found", path)
    if not path.is_file():
        raise InputError(f"{what} is not a file", path)
    return path


def read_scan(path: str | Path, texture: str | Path | None = None,
              confine: Confinement | None = None) -> tuple[ScanMesh, Path | None]:
    """The scan, and the texture file it uses (None for an embedded texture, vertex colours or none).

    `texture` overrides the texture an OBJ's .mtl names (the generic manifest's `scan.texture`).
    `confine`: where the .mtl and the texture it names may lie (None: anywhere; the loaders always pass one).
    """
    path = Path(path)
    mesh = _load_trimesh(path, "scan mesh", maintain_order=False)
    vertices, faces = _geometry(mesh)
    uv = _uv(mesh, len(vertices))
    is_obj = path.suffix.lower() == ".obj"
    texture_file = Path(texture) if texture is not None else None
    what = "texture (scan.texture)"
    if texture_file is None and is_obj:
        texture_file, what = obj_texture_path(path, confine), f"texture (referenced by {path.name}'s material)"
    image: np.ndarray | None = None
    if texture_file is not None:
        image = read_texture(texture_file, what)
    elif uv is not None and path.suffix.lower() == ".glb" and (embedded := _embedded_texture(mesh)) is not None:
        # Only GLB embeds its texture; for OBJ/PLY without a texture file trimesh invents a 2x2 default image.
        image = _as_rgb(embedded, path)
    colors = None
    if image is None and getattr(mesh.visual, "kind", None) == "vertex":
        colors = np.asarray(mesh.visual.vertex_colors, dtype=np.uint8)[:, :3].copy()
    scan = ScanMesh(vertices=vertices, faces=faces, uv=uv, texture=image, vertex_colors=colors,
                    vertex_normals=_file_normals(mesh, len(vertices)))
    return scan, texture_file


def read_mesh_geometry(path: str | Path, what: str = "body mesh") -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces only, in the file's vertex order (a body mesh's rows must match its model's)."""
    return read_mesh_with_normals(path, what)[:2]


def read_mesh_with_normals(
    path: str | Path, what: str = "mesh"
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Vertices, faces (the file's vertex order) and the file's own vertex normals (None where it has none:
    never computed here, so a caller can tell a reconstruction's gradient normals from none)."""
    mesh = _load_trimesh(Path(path), what, maintain_order=True)
    vertices, faces = _geometry(mesh)
    return vertices, faces, _file_normals(mesh, len(vertices))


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


def obj_texture_path(obj_path: Path, confine: Confinement | None = None) -> Path | None:
    """The texture an OBJ's material uses (`mtllib` -> `map_Kd`), or None when it names no material.

    Raises InputError when the .mtl is missing, lies outside `confine` or names a texture outside it, or
    the used materials name more than one texture.
    """
    text = obj_path.read_bytes()
    libraries = _directives(text, b"mtllib")
    used = set(_directives(text, b"usemtl"))
    textures: dict[str, Path] = {}
    for name in libraries:
        mtl = obj_path.parent / name
        if confine is not None:
            confine.check(mtl, "mtllib", obj_path, name)
        require_file(mtl, f"material file (mtllib of {obj_path.name})")
        for material, tex in _mtl_textures(mtl).items():
            if not used or material in used:
                textures[material] = (mtl.parent / tex)
                if confine is not None:
                    confine.check(textures[material], f"map_Kd of material '{material}'", mtl, tex)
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
    if suffix == ".obj":
        check_obj_complete(path, what)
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
    if suffix == ".ply":
        check_ply_complete(path, what, len(loaded.vertices), len(loaded.faces))
    return loaded


def check_ply_complete(path: Path, what: str, n_vertices: int, n_faces: int) -> None:
    """InputError when a PLY holds fewer vertices or faces than its header declares (trimesh reads a cut
    ASCII PLY without complaint; a cut binary one it refuses itself)."""
    with path.open("rb") as fh:
        header = fh.read(65536).split(b"end_header", 1)[0]
    declared = {}
    for line in header.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == b"element" and parts[2].isdigit():
            declared[parts[1].decode("ascii", "replace")] = int(parts[2])
    for element, loaded in (("vertex", n_vertices), ("face", n_faces)):
        if loaded < declared.get(element, 0):  # polygons split into triangles only add faces
            raise InputError(f"{what} holds {loaded} of the {declared[element]} {element} records its header "
                             "declares: the file looks truncated; copy or export it again", path)


def check_obj_complete(path: Path, what: str) -> None:
    """InputError when an OBJ looks cut off: its last line stops mid-record, or many vertices are on no face.

    A file cut exactly at a line end inside its face list is found by the unused vertices it leaves.
    """
    text = path.read_bytes()
    last = text.rsplit(b"\n", 1)[-1].strip()
    if last and _incomplete_record(last):
        shown = last[:40].decode("utf-8", "replace")
        raise InputError(f"{what} ends in the middle of a line ('{shown}'): the file looks truncated; "
                         "copy or export it again", path)
    faces = re.findall(rb"(?m)^f[ \t]([^\r\n]*)", text)
    n_vertices = text.count(b"\nv ") + text.count(b"\nv\t") + int(text[:2] in (b"v ", b"v\t"))
    if not faces or not n_vertices:
        return  # nothing to count: the loader reports an empty mesh
    on_a_face = np.zeros(n_vertices + 1, dtype=bool)
    for start in range(0, len(faces), _FACE_LINES_PER_CHUNK):  # chunks bound the memory of a 1M-face file
        chunk = b" " + b" ".join(faces[start:start + _FACE_LINES_PER_CHUNK])
        # A corner's vertex index is the number after whitespace (in v/vt/vn the others follow a '/').
        used = np.array(re.findall(rb"[ \t](-?\d+)", chunk), dtype=np.int64)
        if used.min(initial=1) < 1:
            return  # relative (negative) indices: counting needs their order; rare enough to trust
        on_a_face[used[used <= n_vertices]] = True  # out-of-range indices are the loader's to report
    unused = n_vertices - int(on_a_face[1:].sum())
    if unused > MAX_UNUSED_OBJ_VERTICES * n_vertices:
        raise InputError(f"{what} has {unused} of {n_vertices} vertices ({unused / n_vertices:.0%}) on no face: "
                         "the file looks cut off in its face list; copy or export it again", path)


def _incomplete_record(line: bytes) -> bool:
    """Whether an OBJ's last line (no newline after it) stops inside a record."""
    parts = line.split()
    keyword, values = parts[0], parts[1:]
    if keyword == b"f":
        return len(values) < 3 or any(v.endswith(b"/") or not v.split(b"/")[0].lstrip(b"-").isdigit() for v in values)
    if keyword in (b"v", b"vn", b"vt"):
        if len(values) < (2 if keyword == b"vt" else 3):
            return True
        try:
            [float(v) for v in values]
        except ValueError:
            return True
    return False


def _geometry(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    vertices = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3).copy()
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3).copy()
    return vertices, faces


def _uv(mesh: trimesh.Trimesh, n_vertices: int) -> np.ndarray | None:
    uv = getattr(mesh.visual, "uv", None)
    if uv is None or len(uv) != n_vertices:
        return None
    return np.asarray(uv, dtype=np.float64)[:, :2].copy()


def _file_normals(mesh: trimesh.Trimesh, n_vertices: int) -> np.ndarray | None:
    """The vertex normals the file itself holds (OBJ `vn`, PLY nx/ny/nz), or None.

    With process=False trimesh keeps a file's normals in its cache, one per (split) vertex: an OBJ's vertices
    are split per distinct v/vt/vn corner, so per-corner `vn` indices map exactly. Reading `mesh.vertex_normals`
    would compute normals where the file has none, so look in the cache, as trimesh's own OBJ export does.
    Raw, not normalised: datagen.subjects.normals averages them over the copies of each position.
    """
    cached = getattr(getattr(mesh, "_cache", None), "cache", {}).get("vertex_normals")
    if cached is None or np.shape(cached) != (n_vertices, 3):
        return None
    return np.asarray(cached, dtype=np.float64).copy()


def _embedded_texture(mesh: trimesh.Trimesh):
    material = getattr(mesh.visual, "material", None)
    return getattr(material, "baseColorTexture", None)  # glTF's PBR base colour


def _as_rgb(image, path: Path) -> np.ndarray:
    if not isinstance(image, Image.Image):
        raise InputError("texture is not an image", path)
    if image.mode in ("I", "I;16", "F"):  # 16-bit grey: scale to 8 bits before expanding to RGB
        image = Image.fromarray((np.asarray(image, dtype=np.float64) / 256.0).clip(0, 255).astype(np.uint8))
    return np.asarray(image.convert("RGB"), dtype=np.uint8).copy()

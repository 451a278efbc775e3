"""The import graph keeps its layers (docs: /work/shared/DESIGN.md "Layers", README "Layout").

Every module of datagen and sesdf is parsed (module-level and function-level imports, `from X import Y`
where Y is a module); each datagen module has a layer, and an import may only point to a lower layer or
to its own package. sesdf uses datagen only through `datagen.api`. There is no exceptions list.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# datagen's packages (and top-level modules) from the bottom up; a stage imports only those below it.
LAYERS = {
    "core": 0,  # camera convention, errors, atomic writes, encoders, config parser, seeding, ids
    "subjects": 1,
    "synth": 2,
    "render": 3,
    "sample": 4,
    "shards": 5,
    "export": 6,  # shards -> PIFu / ICON folder layouts
    "fit": 7,
    "run": 8,  # the pipeline: recipe, subject loop, executors, batch commands
    "api": 9,  # the public surface sesdf and outside trainers use
    "cli": 10,
}


def module_files(package: str) -> dict[str, Path]:
    files = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return files


MODULES = {**module_files("datagen"), **module_files("sesdf")}


def imported_modules(module: str, path: Path) -> set[str]:
    """Every datagen/sesdf module that `module` imports anywhere in its body."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the package, `level - 1` packages up
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            for alias in node.names:  # `from datagen.shards import layout` imports the module layout
                found.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base)
    return {name for name in found if name.split(".")[0] in ("datagen", "sesdf")}


def layer(module: str) -> int | None:
    parts = module.split(".")
    if parts == ["datagen"]:
        return 0  # the package itself holds only the version
    return LAYERS.get(parts[1])


def room(module: str) -> str:
    """The package a module belongs to (a stage, core, run) or the top-level module itself."""
    return ".".join(module.split(".")[:2])


def test_every_datagen_module_has_a_layer():
    unplaced = sorted(m for m in MODULES if m.startswith("datagen") and layer(m) is None)
    assert not unplaced, f"place these modules in LAYERS: {unplaced}"


def test_datagen_imports_only_lower_layers_or_its_own_package():
    upward = []
    for module, path in MODULES.items():
        if not module.startswith("datagen"):
            continue
        for target in sorted(imported_modules(module, path)):
            if target.startswith("sesdf"):
                upward.append(f"{module} -> {target} (datagen never imports the trainer)")
            elif None in (layer(module), layer(target)):
                continue  # unplaced: the test above names it
            elif room(target) != room(module) and layer(target) >= layer(module):
                upward.append(f"{module} (layer {layer(module)}) -> {target} (layer {layer(target)})")
    assert not upward, "imports that run up or across a layer:\n" + "\n".join(upward)


def test_sesdf_uses_only_the_public_api():
    internal = [
        f"{module} -> {target}"
        for module, path in MODULES.items()
        if module.startswith("sesdf")
        for target in sorted(imported_modules(module, path))
        if target.startswith("datagen") and target != "datagen.api"
    ]
    assert not internal, "sesdf must import datagen.api only:\n" + "\n".join(internal)


def test_sesdf_names_only_what_the_api_exports():
    import datagen.api

    used = set()
    for module, path in MODULES.items():
        if module.startswith("sesdf"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom) and node.module == "datagen.api":
                    used.update(alias.name for alias in node.names)
    assert used <= set(datagen.api.__all__), sorted(used - set(datagen.api.__all__))
    for name in datagen.api.__all__:  # each export resolves (the lazy ones import their module here)
        assert getattr(datagen.api, name) is not None, name

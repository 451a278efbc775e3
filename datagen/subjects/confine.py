"""Inputs stay inside the dataset: every file a subject reads must resolve (symlinks and `..` followed) under
one of the allowed folders, unless the user opts out (`--allow-outside-inputs`).

The dataset root is the folder given to the command (for a single subject path, its folder). THUman2.0's
fit folder (`--smplx-dir`, or the `smplx` folder found inside or beside the dataset) is allowed too. The
user's SMPL-X model file is not dataset input and is never confined.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from datagen.core.errors import InputError

OPT_IN = "--allow-outside-inputs"


def dataset_root(path: str | Path) -> Path:
    """The folder that confines the inputs of `path` (a dataset or subject folder, or a subject file)."""
    path = Path(path)
    return path if path.is_dir() else path.parent


@dataclass(frozen=True)
class Confinement:
    roots: tuple[Path, ...]  # resolved folders inputs may come from
    allow_outside: bool = False

    @classmethod
    def under(cls, root: str | Path, allow_outside: bool = False) -> Confinement:
        return cls((Path(root).resolve(),), allow_outside)

    def also(self, folder: str | Path) -> Confinement:
        """The same confinement with `folder` allowed as well."""
        return Confinement((*self.roots, Path(folder).resolve()), self.allow_outside)

    def allows(self, path: str | Path) -> bool:
        if self.allow_outside:
            return True
        real = Path(path).resolve()
        return any(real.is_relative_to(root) for root in self.roots)

    def check(self, path: str | Path, what: str, named_in: str | Path | None = None, as_written: str = "") -> Path:
        """`path` unchanged when it is allowed; else an InputError naming the file that refers to it.

        named_in: the file whose entry gave `path` (a manifest, an .mtl); as_written: that entry's text.
        The target is described by what the user wrote, never by its absolute path (errors reach manifests).
        """
        path = Path(path)
        if self.allows(path):
            return path
        if named_in is None:
            raise InputError(f"{what} resolves outside the dataset folder (through a symlink); inputs are confined "
                             f"to it unless you pass {OPT_IN}", path)
        shown = "is an absolute path" if Path(as_written).is_absolute() else f"'{as_written}' resolves"
        raise InputError(f"{what} {shown} outside the dataset folder; inputs are confined to it unless you pass "
                         f"{OPT_IN}", named_in)

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from datagen.core.errors import InputError
from datagen.subjects.canonical import to_canonical
from datagen.subjects.load import load_subject
from datagen.subjects.record import BodyFit, ScanMesh, Subject
from datagen.subjects.validate import validate_subject
from tests.subjects.bad_inputs import CASES
from tests.subjects.fixtures import person


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_gives_one_line_naming_file_and_problem(tmp_path, name, smplx_model_file):
    case = CASES[name](tmp_path)
    with pytest.raises(InputError) as err:
        subject = load_subject(case.path, smplx_model=smplx_model_file if case.needs_smplx_model else None)
        to_canonical(subject)  # the fit check is part of accepting a subject
    message = str(err.value)
    assert "\n" not in message
    assert err.value.path == str(case.file), message
    assert case.fragment in err.value.problem, message
    assert not (tmp_path / "EXECUTED").exists()


def _good() -> Subject:
    v, f, uv = person()
    bv, bf, _ = person(radius=0.14)
    return Subject(id="g", scan=ScanMesh(vertices=v, faces=f, uv=uv, texture=np.zeros((2, 2, 3), np.uint8)),
                   body=BodyFit(vertices=bv, faces=bf, joints=np.zeros((1, 3)), model="mesh", pelvis_index=0),
                   provenance={"scan": "scan.obj", "body": "body.ply"})


def test_validate_in_memory_subjects():
    good = _good()
    assert validate_subject(good) is good
    cases = [
        (replace(good.scan, texture=None), "scan.obj", "texture coordinates but no texture"),
        (replace(good.scan, uv=None), "scan.obj", "has a texture but no texture coordinates"),
        (replace(good.scan, texture=np.zeros((2, 2), np.uint8)), "scan.obj", "texture has shape (2, 2)"),
        (replace(good.scan, faces=good.scan.faces[:, :2]), "scan.obj", "expected (M, 3) triangles"),
        (replace(good.scan, faces=good.scan.faces - 1), "scan.obj", "face indices out of range (-1.."),
        (replace(good.scan, vertex_colors=np.zeros((3, 3), np.uint8)), "scan.obj", "vertex colours have shape"),
    ]
    for scan, path, fragment in cases:
        with pytest.raises(InputError) as err:
            validate_subject(replace(good, scan=scan))
        assert err.value.path == path and fragment in err.value.problem
    bad_body = replace(good.body, pelvis_index=4)
    with pytest.raises(InputError, match="pelvis joint 4 is outside the 1 joints"):
        validate_subject(replace(good, body=bad_body))
    with pytest.raises(InputError, match="'shape' has shape"):
        validate_subject(replace(good, body=replace(good.body, model="anny", params={"shape": np.zeros(2)})))

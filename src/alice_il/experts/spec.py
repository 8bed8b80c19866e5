"""The forms of an expert spec, and the checks of one that need no env, no weights and no torch
(``check_spec``): the command line makes them before torch is imported, so a missing expert file
is refused in a second; ``load_expert`` makes them too, then loads."""

from __future__ import annotations

import os
import re
from pathlib import Path

from alice_il.types import ExpertError
from alice_il.utils import regular_file

#: An exported expert's card (beside its ``weights.safetensors``).
CARD = "card.json"
_MODULE_ATTR = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*")
SPEC_FORMS = (
    "None or 'zoo' (the shipped expert), a directory with card.json (an exported expert), "
    "a path to an SB3 .zip (needs trust_pickle), or 'module:attr' naming a scripted expert (a callable on observation batches)"
)
#: ``MODEL.zip::VECNORMALIZE.pkl`` names an SB3 model together with its VecNormalize statistics.
VECNORM_SEP = "::"


def split_spec(spec: str) -> tuple[str, str | None]:
    """``"m.zip::vn.pkl"`` -> ``("m.zip", "vn.pkl")``; any other spec -> ``(spec, None)``."""
    if VECNORM_SEP in spec and spec.split(VECNORM_SEP, 1)[0].endswith(".zip"):
        model, vn = spec.split(VECNORM_SEP, 1)
        return model, vn
    return spec, None


def check_spec(spec: str | None, vecnormalize: str | os.PathLike[str] | None = None) -> None:
    """Refuse a spec that names nothing: a directory without its card, an SB3 ``.zip`` (or its
    VecNormalize file) that is not a regular file, anything else that is not ``module:attr``.
    The shipped expert (None / ``"zoo"``) is left to ``load_expert``."""
    if spec is None or spec == "zoo":
        return
    model, vn = split_spec(spec)
    if vecnormalize is not None:
        vn = os.fspath(vecnormalize)
    path = Path(model)
    if path.is_dir():
        if not (path / CARD).exists():
            raise ExpertError(f"expert directory {path} has no {CARD}; pass a directory written by train_expert")
    elif model.endswith(".zip"):
        check_zip_files(path, None if vn is None else Path(vn))
    elif not _MODULE_ATTR.fullmatch(spec):
        raise ExpertError(f"unknown expert spec {spec!r} (no such directory or .zip); use {SPEC_FORMS}")


def check_zip_files(path: Path, vn_path: Path | None, vn_flag: str = "--expert-vecnormalize") -> None:
    """An SB3 model (and its VecNormalize statistics) are regular files that exist."""
    regular_file(path, "SB3 model", ExpertError)
    if vn_path is not None:
        regular_file(vn_path, "VecNormalize file", ExpertError)
    if not path.is_file():
        raise ExpertError(f"SB3 model {path} does not exist; check the path")
    if vn_path is not None and not vn_path.is_file():
        raise ExpertError(f"VecNormalize file {vn_path} does not exist; check {vn_flag}")

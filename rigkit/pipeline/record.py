"""The one record of a stage's configuration, written beside its outputs.

Every stage (``fit_frames``, ``fit_recording``, ``stereo_frames``) saves what reproduces its
outputs: the method, the resolved options, the inputs' units and pairing, as one YAML file
(``NAME.conf.yaml`` beside a single output, ``rigkit-STAGE.conf.yaml`` in an output folder).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import RigkitError


def to_plain(value):
    """``value`` with numpy scalars and arrays (also inside dicts, lists and tuples) turned
    into plain Python numbers and lists, which ``yaml.safe_dump`` writes."""
    if isinstance(value, dict):
        return {k: to_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def record_path(written: list[Path], many: bool, stage: str) -> Path:
    """Where the record goes: beside the first output (its name, ``.conf.yaml``), or in the
    output folder as ``rigkit-STAGE.conf.yaml`` when a run wrote several frames."""
    if not written:
        raise RigkitError(
            "no frame was fitted" if stage == "fit" else f"no frame went through {stage}"
        )
    first = Path(written[0])
    return first.parent / f"rigkit-{stage}.conf.yaml" if many else first.with_suffix(".conf.yaml")


def write_record(path, record: dict) -> Path:
    """Write ``record`` (keys in their order) as YAML to ``path``, atomically. Returns it."""
    import yaml

    from ..io import atomic_write_text

    return atomic_write_text(path, yaml.safe_dump(to_plain(record), sort_keys=False))

"""Stages: a method run over inputs (files, folders, a recording), writing outputs plus one
record of the configuration. The commands are argument parsing plus one call into here, and
the examples and the demo call the same functions.

- :func:`fit_frames` (``rigkit fit --depth``): a depth-fitting method over image / depth files;
- :func:`fit_recording` (``rigkit fit --bag``): over mono images paired with a recording;
- :func:`stereo_frames` (``rigkit stereo``): classical stereo over image pairs;
- :func:`read_frames` / :func:`recording_frames`: frames for self-calibration;
- :func:`write_record` and :func:`to_plain`: the one record writer and YAML converter.
"""

from __future__ import annotations

from .fit import FitRun, fit_frames, read_frames
from .fit_worker import check_frame
from .record import record_path, to_plain, write_record
from .recording import fit_recording, recording_frames
from .stereo import StereoRun, stereo_frames

__all__ = [
    "FitRun",
    "StereoRun",
    "check_frame",
    "fit_frames",
    "fit_recording",
    "read_frames",
    "record_path",
    "recording_frames",
    "stereo_frames",
    "to_plain",
    "write_record",
]

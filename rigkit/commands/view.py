"""`rigkit view`: a Rerun recording of a rig and one frame's depth, to turn around in 3-D."""

from __future__ import annotations

from ._common import add_depth_scale  # stdlib only: keeps --help fast

DESCRIPTION = """\
Write a Rerun recording (.rrd) of one frame: every camera of the rig as a frustum at its pose,
the images given, a depth map and its point cloud. Open it with the Rerun viewer ('rerun
scene.rrd', from 'pip install rerun-sdk') and turn the scene around. Needs the optional
dependency: pip install 'rigkit[view]'.

The depth's camera is the one recorded beside it (DEPTH.rig.yaml, written by rigkit fit and
stereo) when it matches a rig camera, else --depth-camera, else the rig's reference.

example (after 'rigkit demo' and the guide's fit):
  rigkit view --rig rigkit-demo/rig.yaml --depth my_depth.png \\
      --image mono=rigkit-demo/mono.png --image realsense=rigkit-demo/realsense_color.png \\
      --out scene.rrd
"""


def add_arguments(p) -> None:
    p.add_argument("--rig", required=True, help="rig file (YAML)")
    p.add_argument("--depth", help="a depth map (.png 16-bit, .npy, .pfm) on one rig camera")
    p.add_argument(
        "--depth-camera",
        metavar="NAME",
        help="the rig camera the depth lies on (default: the one recorded beside the depth, "
        "else the rig's reference)",
    )
    p.add_argument(
        "--image",
        action="append",
        default=[],
        metavar="NAME=FILE",
        help="a camera's image, shown in its frustum and colouring its points (repeatable)",
    )
    p.add_argument("--out", required=True, help="the recording to write (.rrd)")
    add_depth_scale(p)


def run(args) -> int:
    from .. import io
    from ..errors import RigkitError
    from ..evaluate import CAMERA_TOLERANCE_PX, camera_offset_px
    from ..rig import Rig
    from ..view import write_view

    if not args.out.lower().endswith(".rrd"):
        raise RigkitError(f"--out must name a .rrd file, got {args.out}")
    rig = Rig.load(args.rig)
    images = {}
    for item in args.image:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise RigkitError(f"--image expects NAME=FILE, got {item!r}")
        rig[name]  # a clear error for a camera the rig does not have
        images[name] = io.read_image(path)
    depth, cam = None, args.depth_camera
    if args.depth:
        depth = io.read_depth(args.depth, scale=args.depth_scale)
        recorded = io.read_depth_camera(args.depth)
        if cam is None and recorded is not None:
            same = [
                n
                for n, c in rig.cameras.items()
                if camera_offset_px(recorded, c) <= CAMERA_TOLERANCE_PX
            ]
            cam = same[0] if same else None
            if cam is None:
                raise RigkitError(
                    f"{args.depth} lies on a camera that is none of the rig's "
                    f"({', '.join(rig.cameras)}); name it with --depth-camera if you are sure"
                )
    path = write_view(args.out, rig, images, depth, cam)
    shown = f"; depth on {cam or rig.reference}" if depth is not None else ""
    print(
        f"wrote {path}: {len(rig.cameras)} cameras, {len(images)} images{shown}; "
        f"open it with: rerun {path}"
    )
    return 0

"""Facts the simulation (``gazegoal.envs``) and the core share, in a module that imports nothing:
the gaze pixel frame, the stereo image sizes and keys, the default validation split and the names
of the control loops. Flags and configs read them without loading h5py, robosuite or MuJoCo."""

from __future__ import annotations

NOMINAL_FRAME = (1280, 720)  # gaze is stored in pixels of this frame, whatever the images' size
IMAGE_SIZE = (320, 180)  # (width, height) of the stereo frames a collection records unless told
IMAGE_SIDES = (8, 4096)  # the smallest and largest side, in pixels, a camera renders
IMAGE_KEYS = ("obs/stereo_left_image", "obs/stereo_right_image")  # a demo's frames, left eye then right
VALID_FRACTION = 0.2  # the demos held out by the default split (robomimic's masks, bc.py's --valid-fraction)

LOOPS = ("lean", "fast", "stock")  # the control loops of gazegoal.envs.control
DEFAULT_LOOP = "lean"
EXACT_LOOPS = ("lean", "stock")  # the loops that give robosuite's trajectories bit for bit


def check_image_size(width: int, height: int) -> tuple[int, int]:
    """A stereo image size ``(width, height)``, refused in one line when a side lies outside IMAGE_SIDES."""
    low, high = IMAGE_SIDES
    if not (low <= width <= high and low <= height <= high):
        raise ValueError(f"image size: expected each side {low} to {high} pixels, got {width}x{height}")
    return int(width), int(height)


def parse_size(text: str) -> tuple[int, int]:
    """'320x180' -> (320, 180)."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"bad image size {text!r}: expected WIDTHxHEIGHT, for example 320x180") from None
    return check_image_size(width, height)

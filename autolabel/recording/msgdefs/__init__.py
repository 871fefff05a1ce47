"""Message definitions of the GNSS heading types that ROS distributions do not ship.

`ros1/` and `ros2/` hold `.msg` files laid out as `<package>/msg/<Name>.msg`, in each ROS
generation's own style (ROS 1 `Header`, camelCase u-blox fields; ROS 2 `std_msgs/Header`,
snake_case fields). `types_from_dir` reads the same layout from a user's `--msg-dir`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from rosbags.interfaces.typing import Typesdict
from rosbags.typesys import TypesysError, get_types_from_msg

from autolabel.errors import BagError

HERE = Path(__file__).resolve().parent

__all__ = ["bundled_types", "types_from_dir"]


def _msgtype_of(path: Path) -> str:
    """Return 'pkg/msg/Name' of a .msg file in pkg/msg/ or pkg/."""
    parent = path.parent
    package = parent.parent.name if parent.name == "msg" else parent.name
    return f"{package}/msg/{path.stem}"


def types_from_dir(path: str | Path) -> Typesdict:
    """Parse every `.msg` file below `path` into rosbags type definitions.

    The package of each file is the folder above its `msg/` folder (`pkg/msg/Name.msg`), or
    its own folder when there is no `msg/` level.

    Raises:
        BagError: when the folder does not exist, holds no .msg file, or a file does not parse.
    """
    root = Path(path)
    if not root.is_dir():
        raise BagError(f"{root}: --msg-dir is not a folder")
    files = sorted(root.rglob("*.msg"))
    if not files:
        raise BagError(f"{root}: no .msg files found (expected <package>/msg/<Name>.msg)")
    types: Typesdict = {}
    for file in files:
        name = _msgtype_of(file)
        try:
            types.update(get_types_from_msg(file.read_text(encoding="utf-8"), name))
        except (TypesysError, UnicodeDecodeError) as err:
            raise BagError(f"{file}: not a valid .msg definition of {name}: {err}") from err
    return types


def bundled_types(ros: Literal[1, 2]) -> Typesdict:
    """Return the bundled definitions for ROS 1 or ROS 2 recordings."""
    return types_from_dir(HERE / f"ros{ros}")

"""Rewrite the include folders that the ROS 2 PyPI wheels baked into their cmake exports.

About ten ``share/*/cmake/*__rosidl_generator_pyExport.cmake`` files name the wheel build host's
Python and numpy include folders (``/opt/python/cp311-cp311/...``); building an interfaces
package that depends on them fails until they name this interpreter's folders. Idempotent:
a second run finds nothing to change.

Usage: ``python scripts/fix_rosidl_cmake.py VENV``
"""

from __future__ import annotations

import re
import sys
import sysconfig
from pathlib import Path

import numpy

PATTERN = re.compile(r'INTERFACE_INCLUDE_DIRECTORIES "([^"]*)"')


def fixed_line(value: str, python_inc: str, numpy_inc: str) -> str:
    """Return the include list with foreign Python and numpy folders replaced."""
    parts = []
    for part in value.split(";"):
        if "numpy" in part and part.rstrip("/").endswith("include"):
            part = numpy_inc
        elif re.search(r"/include/python3\.\d+$", part.rstrip("/")):
            part = python_inc
        parts.append(part)
    return ";".join(parts)


def main(argv: list[str]) -> int:
    """Fix every export file under ``argv[1]/share``; print how many changed."""
    prefix = Path(argv[1] if len(argv) > 1 else sys.prefix)
    python_inc = sysconfig.get_paths()["include"]
    numpy_inc = numpy.get_include()
    changed = 0
    for path in sorted(prefix.glob("share/*/cmake/*__rosidl_generator_pyExport.cmake")):
        text = path.read_text()
        new = PATTERN.sub(
            lambda m: (
                f'INTERFACE_INCLUDE_DIRECTORIES "{fixed_line(m.group(1), python_inc, numpy_inc)}"'
            ),
            text,
        )
        if new != text:
            path.write_text(new)
            changed += 1
    print(f"[setup] rosidl cmake exports fixed: {changed} changed", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))

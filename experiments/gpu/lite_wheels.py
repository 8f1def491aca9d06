"""Builds .whl_lite/ from .whl/ (../shared/device/wheels.sh): the wheels a Push-T job needs,
small enough that two 20 MB policy exports fit beside them in the device tool's 64 MiB carry.

    python experiments/gpu/lite_wheels.py      # then: carry [".whl_lite", ...], WHL=.whl_lite

Leaves out mujoco-studio and pyopengl (never imported by the sweep or training scripts) and
copies mujoco-mjx without its 6.5 MB `mujoco/mjx/test_data/` (and those lines of its RECORD).
"""

import os
import shutil
import sys
import zipfile

SKIP = ("mujoco_studio", "pyopengl")


def main(src=".whl", dst=".whl_lite"):
    if not os.path.isdir(src):
        sys.exit(f"error: no {src}/ folder; run ../shared/device/wheels.sh first")
    os.makedirs(dst, exist_ok=True)
    for name in sorted(os.listdir(src)):
        if not name.endswith(".whl") or name.lower().startswith(SKIP):
            continue
        if not name.startswith("mujoco_mjx"):
            shutil.copyfile(os.path.join(src, name), os.path.join(dst, name))
            continue
        with zipfile.ZipFile(os.path.join(src, name)) as zi, \
                zipfile.ZipFile(os.path.join(dst, name), "w", zipfile.ZIP_DEFLATED) as zo:
            for info in zi.infolist():
                if info.filename.startswith("mujoco/mjx/test_data/"):
                    continue
                data = zi.read(info)
                if info.filename.endswith(".dist-info/RECORD"):
                    data = b"\n".join(l for l in data.split(b"\n") if not l.startswith(b"mujoco/mjx/test_data/"))
                zo.writestr(info, data)
    total = sum(os.path.getsize(os.path.join(dst, n)) for n in os.listdir(dst))
    print(f"{dst}/: {len(os.listdir(dst))} wheels, {total / 2**20:.1f} MiB")


if __name__ == "__main__":
    main()

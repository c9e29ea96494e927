"""MuJoCo's C functions callable from numba-compiled code.

The shared library of the installed ``mujoco`` wheel is loaded into the process with
``llvmlite.binding.load_library_permanently``, and each function is declared as a
``numba.types.ExternalFunction``: LLVM resolves the symbol by name when the kernel is
linked, so the compiled kernels can be cached on disk (ctypes function pointers would be
baked into the code as addresses, which numba refuses to cache). ``mjModel*`` and
``mjData*`` are passed as 64-bit integers (``MjModel._address``), as are array pointers.
"""

from __future__ import annotations

from pathlib import Path

import llvmlite.binding
import mujoco
from numba import types

from safe_invariance_env.errors import MissingFileError


def _library() -> Path:
    """The wheel's ``libmujoco.so*`` / ``mujoco.dll`` / ``libmujoco*.dylib``."""
    folder = Path(mujoco.__file__).parent
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        found = sorted(folder.glob(pattern))
        if found:
            return found[0]
    raise MissingFileError(f"no MuJoCo shared library in {folder}")


llvmlite.binding.load_library_permanently(str(_library()))

_POINTER = types.uint64

#: void mj_fullM(const mjModel* m, const mjData* d, mjtNum* dst): dense M (nv × nv).
mj_fullM = types.ExternalFunction("mj_fullM", types.void(_POINTER, _POINTER, _POINTER))
#: void mj_jac(m, d, jacp, jacr, const mjtNum point[3], int body): point Jacobian (3 × nv).
mj_jac = types.ExternalFunction(
    "mj_jac", types.void(_POINTER, _POINTER, _POINTER, _POINTER, _POINTER, types.int32)
)
#: void mj_jacDot(m, d, jacp, jacr, const mjtNum point[3], int body): its time derivative.
mj_jacDot = types.ExternalFunction(
    "mj_jacDot", types.void(_POINTER, _POINTER, _POINTER, _POINTER, _POINTER, types.int32)
)
#: void mj_kinematics(const mjModel* m, mjData* d).
mj_kinematics = types.ExternalFunction("mj_kinematics", types.void(_POINTER, _POINTER))
#: void mj_comPos(const mjModel* m, mjData* d).
mj_comPos = types.ExternalFunction("mj_comPos", types.void(_POINTER, _POINTER))
#: void mj_comVel(const mjModel* m, mjData* d).
mj_comVel = types.ExternalFunction("mj_comVel", types.void(_POINTER, _POINTER))
#: void mj_rne(const mjModel* m, mjData* d, int flg_acc, mjtNum* result).
mj_rne = types.ExternalFunction("mj_rne", types.void(_POINTER, _POINTER, types.int32, _POINTER))
#: void mj_step1(const mjModel* m, mjData* d): position and velocity stages, before the control.
mj_step1 = types.ExternalFunction("mj_step1", types.void(_POINTER, _POINTER))
#: void mj_step2(const mjModel* m, mjData* d): actuation, acceleration, integration.
mj_step2 = types.ExternalFunction("mj_step2", types.void(_POINTER, _POINTER))

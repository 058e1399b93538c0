"""Choose the headless OpenGL platform, once, before anything imports OpenGL.

Order: ``PYOPENGL_PLATFORM`` if the user set it; else EGL (Mesa's libEGL,
software rendering included); else OSMesa. Where neither works,
:class:`GLUnavailableError` says so in one line and names the fix.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

from fidtrack.vision.errors import GLUnavailableError

FIX = ("install Mesa's EGL and DRI drivers (Debian/Ubuntu: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) "
       "or OSMesa (apt-get install libosmesa6), or set PYOPENGL_PLATFORM")

_chosen: str | None = None


def _egl_works() -> bool:
    """True when libEGL loads and initialises a display on an EGL device (as pyrender does),
    or on the default display."""
    for name in ("libEGL.so.1", ctypes.util.find_library("EGL")):
        if not name:
            continue
        try:
            egl = ctypes.CDLL(name)
        except OSError:
            continue
        try:
            vp = ctypes.c_void_p
            egl.eglGetProcAddress.restype = vp
            egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
            egl.eglInitialize.argtypes = [vp, vp, vp]
            egl.eglTerminate.argtypes = [vp]
            egl.eglGetDisplay.restype = vp
            egl.eglGetDisplay.argtypes = [vp]
            displays = []
            q = egl.eglGetProcAddress(b"eglQueryDevicesEXT")
            g = egl.eglGetProcAddress(b"eglGetPlatformDisplayEXT")
            if q and g:
                query = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.POINTER(vp), ctypes.POINTER(ctypes.c_int))(q)
                get = ctypes.CFUNCTYPE(vp, ctypes.c_uint, vp, vp)(g)
                devs = (vp * 8)()
                n = ctypes.c_int()
                if query(8, devs, ctypes.byref(n)) and n.value > 0:
                    displays.append(get(0x313F, devs[0], None))  # EGL_PLATFORM_DEVICE_EXT
            displays.append(egl.eglGetDisplay(None))
            for dpy in displays:
                if not dpy:
                    continue
                major, minor = ctypes.c_int(), ctypes.c_int()
                if egl.eglInitialize(dpy, ctypes.byref(major), ctypes.byref(minor)):
                    egl.eglTerminate(dpy)
                    return True
        except AttributeError:
            continue
    return False


def _osmesa_works() -> bool:
    for name in ("libOSMesa.so.8", "libOSMesa.so.6", ctypes.util.find_library("OSMesa")):
        if not name:
            continue
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            continue
    return False


def choose_platform() -> str:
    """Set ``PYOPENGL_PLATFORM`` (if unset) and return the platform in use."""
    global _chosen
    if _chosen:
        return _chosen
    env = os.environ.get("PYOPENGL_PLATFORM")
    if env:
        _chosen = env
        return env
    if "OpenGL" in sys.modules:
        raise GLUnavailableError(
            "OpenGL was imported before fidtrack chose a platform; set PYOPENGL_PLATFORM=egl before importing it")
    if _egl_works():
        _chosen = "egl"
    elif _osmesa_works():
        _chosen = "osmesa"
    else:
        raise GLUnavailableError(f"no headless OpenGL (EGL or OSMesa) works here: {FIX}")
    os.environ["PYOPENGL_PLATFORM"] = _chosen
    return _chosen


def import_pyrender():
    """Import pyrender after choosing the platform; the only import site of pyrender."""
    choose_platform()
    try:
        import pyrender
    except ImportError as e:
        raise GLUnavailableError(f"pyrender cannot be imported ({e}); pip install pyrender2") from None
    return pyrender

"""Offscreen rendering of meshes with pyrender, with cameras framed in the gravity-aligned frame.

Conventions:

* Cameras are framed in the gravity-aligned frame (y up; for the pipeline's grids the floor is at
  y = 0). Meshes in another frame come with ``aligned_from_world``, a 4x4 rigid transform.
* :class:`Camera` poses follow pyrender (OpenGL): camera-to-aligned, x right, y up, looking
  along -z. Pixel coordinates are (u right, v down) with pixel centres at integers.
* Shading is computed here, per face, from a light fixed to the camera (Lambert, two-sided, plus
  ambient), and drawn unlit (``RenderFlags.FLAT``): an image depends only on the mesh, the
  camera and :class:`RenderConfig`, not on the GL driver's lighting.

The OpenGL platform: ``PYOPENGL_PLATFORM`` is respected when set. Otherwise it is set, before
PyOpenGL is first imported, to ``egl`` when an EGL display can be initialised (Mesa's llvmpipe
software driver on machines without a GPU), else to ``osmesa`` when libOSMesa loads. When neither
gives a context, :func:`require_offscreen` raises a DependencyError naming the packages to install.
"""
from __future__ import annotations

import ctypes
import logging
import os
from dataclasses import dataclass

import numpy as np

from reconstruct.runtime.errors import DependencyError, InputError
from viz.mesh import Mesh

log = logging.getLogger(__name__)

VIEWS = ("top", "persp")
COLOR_MODES = ("rgb", "semantic", "plain", "completed")
#: What to install when no offscreen context can be made (Debian / Ubuntu package names).
EGL_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri"
OSMESA_PACKAGES = "libosmesa6"
#: Sizes above this are refused: llvmpipe renders them, but slowly and in a lot of memory.
MAX_IMAGE_SIDE = 8192


@dataclass(frozen=True)
class RenderConfig:
    """Everything that decides an image besides the mesh; fixed defaults make images repeatable."""

    size: tuple[int, int] = (640, 480)
    """Image width and height, pixels."""
    view: str = "persp"
    """'top': bird's-eye view straight down (see :func:`view_rotation`); 'persp': three-quarter view
    from above a corner."""
    ceiling_cut: float | None = 2.0
    """Faces higher than this above the floor (the lowest point of the framed box, aligned y) are
    cut away, so rooms can be seen into; metres. None keeps everything."""
    azimuth_deg: float = 35.0
    """'persp': direction of the camera around the up axis, from +z towards +x, degrees."""
    elevation_deg: float = 40.0
    """'persp': angle of the viewing direction below the horizontal, degrees."""
    yfov_deg: float = 45.0
    """Vertical field of view, degrees."""
    margin: float = 0.04
    """Fraction of the image kept free around the framed box on its tightest side."""
    background: tuple[int, int, int] = (255, 255, 255)
    """RGB of pixels that show no surface."""
    plain_color: tuple[int, int, int] = (190, 190, 190)
    """RGB of surfaces in 'plain' mode, and in 'rgb' and 'completed' modes for meshes without colours."""
    completed_tint: tuple[int, int, int] = (255, 120, 0)
    """'completed' mode: the colour that completed surface (vertices with ``observed`` False) is
    blended towards."""
    completed_blend: float = 0.7
    """'completed' mode: how far completed surface is blended towards ``completed_tint`` (0: not
    at all, 1: the tint alone)."""
    ambient: float = 0.45
    """Brightness of a face lit edge-on (or from behind), as a fraction of its colour."""
    diffuse: float = 0.55
    """Brightness a face gains when it faces the light (Lambert), as a fraction of its colour."""
    light_direction: tuple[float, float, float] = (-0.35, 0.5, 1.0)
    """Direction towards the light in the camera frame (x right, y up, z towards the viewer)."""
    cull_back_faces: bool = True
    """Skip faces seen from behind: toolkit meshes face free space, so walls between the camera
    and a room's inside vanish."""
    antialias: bool = True
    """4x multisampling (EGL only). Golden-image tests turn it off so that edge pixels do not
    depend on the driver's sample pattern."""

    def __post_init__(self):
        w, h = self.size
        if int(w) != w or int(h) != h or not (0 < w <= MAX_IMAGE_SIDE and 0 < h <= MAX_IMAGE_SIDE):
            raise InputError(f"image size must be two integers in [1, {MAX_IMAGE_SIDE}], got {w}x{h}")
        object.__setattr__(self, "size", (int(w), int(h)))
        if self.view not in VIEWS:
            raise InputError(f"view must be one of {', '.join(VIEWS)}, got {self.view!r}")
        if self.ceiling_cut is not None and not self.ceiling_cut > 0:
            raise InputError(f"ceiling_cut must be positive metres or None, got {self.ceiling_cut}")
        if not 0 < self.yfov_deg < 170:
            raise InputError(f"yfov_deg must be in (0, 170), got {self.yfov_deg}")
        if not 0 <= self.margin < 0.5:
            raise InputError(f"margin must be in [0, 0.5), got {self.margin}")
        if not -90 <= self.elevation_deg <= 90:
            raise InputError(f"elevation_deg must be in [-90, 90], got {self.elevation_deg}")
        if np.linalg.norm(self.light_direction) == 0:
            raise InputError("light_direction must not be zero")
        if not 0 <= self.completed_blend <= 1:
            raise InputError(f"completed_blend must be in [0, 1], got {self.completed_blend}")


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera in the gravity-aligned frame (see the module docstring for axes)."""

    pose: np.ndarray  #: (4, 4) camera-to-aligned, OpenGL axes (looking along -z)
    yfov: float  #: vertical field of view, radians
    width: int  #: pixels
    height: int  #: pixels
    znear: float  #: metres
    zfar: float  #: metres

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) pixel coordinates (u right, v down) and (N,) depth in front of the camera, metres."""
        p = np.asarray(points, np.float64)
        r, t = self.pose[:3, :3], self.pose[:3, 3]
        cam = (p - t) @ r
        depth = -cam[:, 2]
        f = 0.5 * self.height / np.tan(self.yfov / 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = f * cam[:, 0] / depth + (self.width - 1) / 2
            v = -f * cam[:, 1] / depth + (self.height - 1) / 2
        return np.stack([u, v], axis=1), depth


def view_rotation(config: RenderConfig, bounds: np.ndarray | None = None) -> np.ndarray:
    """(3, 3) camera-to-aligned rotation of ``config.view``: columns are the camera's x (right),
    y (up in the image) and z (back, towards the viewer).

    The top view has x to the right and -z up in the image, turned by 90 degrees (z to the right,
    x up) when that puts the longer horizontal side of ``bounds`` along the image's longer side.
    """
    if config.view == "top":
        back, image_up = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, -1.0])
        if bounds is not None:
            extent = np.ptp(np.asarray(bounds, np.float64), axis=0)
            width, height = config.size
            if (extent[2] > extent[0]) != (height > width) and extent[0] != extent[2] and width != height:
                image_up = np.array([1.0, 0.0, 0.0])
    else:
        az, el = np.radians(config.azimuth_deg), np.radians(config.elevation_deg)
        back = np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
        image_up = np.array([0.0, 1.0, 0.0]) if abs(el) < np.radians(89) else np.array([0.0, 0.0, -1.0])
    right = np.cross(image_up, back)
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(back, right), back], axis=1)


def frame_camera(bounds: np.ndarray, config: RenderConfig) -> Camera:
    """The camera of ``config.view`` that sees all of the box ``bounds`` ((2, 3) min and max
    corners, aligned frame, metres), leaving ``config.margin`` free on its tightest side."""
    lo, hi = np.asarray(bounds, np.float64)
    width, height = config.size
    rotation = view_rotation(config, np.array([lo, hi]))
    centre = (lo + hi) / 2
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    q = (corners - centre) @ rotation  # corners in camera axes, relative to the box centre
    ty = np.tan(np.radians(config.yfov_deg) / 2) * (1 - 2 * config.margin)
    tx = ty * width / height
    # A corner at (x, y, z) is inside the view from distance d when |x| <= tx (d - z), same for y.
    distance = max(float(np.max(q[:, 2] + np.abs(q[:, 0]) / tx)), float(np.max(q[:, 2] + np.abs(q[:, 1]) / ty)))
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 0.05)
    distance = max(distance, float(q[:, 2].max()) + 0.1 * radius)
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = centre + distance * rotation[:, 2]
    nearest, farthest = distance - float(q[:, 2].max()), distance - float(q[:, 2].min())
    return Camera(pose, float(np.radians(config.yfov_deg)), width, height,
                  znear=max(1e-3, 0.5 * nearest), zfar=2.0 * farthest + 1.0)


def ceiling_height(bounds: np.ndarray, ceiling_cut: float | None) -> float | None:
    """The aligned height above which surfaces are cut away: ``ceiling_cut`` above the floor,
    which is the bottom of ``bounds``; None for no cut."""
    return None if ceiling_cut is None else float(np.asarray(bounds)[0, 1]) + ceiling_cut


def clip_below(corners: np.ndarray, attributes: np.ndarray, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Triangles cut by the plane y = ``height``, keeping the parts below it.

    Args:
        corners: (M, 3, 3) corner positions per triangle, aligned frame.
        attributes: (M, 3, K) per-corner values (colours), interpolated linearly along cut edges.

    Returns (M', 3, 3) corners and (M', 3, K) attributes, winding kept. A triangle with one corner
    above the plane becomes two triangles, one with two corners above becomes one.
    """
    above = corners[:, :, 1] > height
    count = above.sum(axis=1)
    kept_c, kept_a = [corners[count == 0]], [attributes[count == 0]]
    rows = np.arange(len(corners))
    for n_above in (1, 2):
        sel = rows[count == n_above]
        if len(sel) == 0:
            continue
        # Roll each triangle (a cyclic shift keeps the winding) so that its odd corner comes first:
        # the one above the plane when one is, the one below when two are.
        odd = above[sel] if n_above == 1 else ~above[sel]
        order = (np.argmax(odd, axis=1)[:, None] + np.arange(3)) % 3
        p = corners[sel[:, None], order]
        a = attributes[sel[:, None], order]

        def cut(i, j):  # where edge corner i -> corner j crosses the plane
            t = ((height - p[:, i, 1]) / (p[:, j, 1] - p[:, i, 1]))[:, None]
            return p[:, i] + t * (p[:, j] - p[:, i]), a[:, i] + t * (a[:, j] - a[:, i])

        p01, a01 = cut(0, 1)
        p02, a02 = cut(0, 2)
        if n_above == 1:  # the quad (p01, p1, p2, p02), as two triangles
            kept_c += [np.stack([p01, p[:, 1], p[:, 2]], 1), np.stack([p01, p[:, 2], p02], 1)]
            kept_a += [np.stack([a01, a[:, 1], a[:, 2]], 1), np.stack([a01, a[:, 2], a02], 1)]
        else:
            kept_c.append(np.stack([p[:, 0], p01, p02], 1))
            kept_a.append(np.stack([a[:, 0], a01, a02], 1))
    return np.concatenate(kept_c), np.concatenate(kept_a)


def face_corner_colors(mesh: Mesh, color: str, config: RenderConfig) -> np.ndarray:
    """(M, 3, 3) uint8 RGB at each face's corners for colour mode ``color``.

    'semantic' gives each face one palette colour, its corners' majority label
    (:func:`viz.mesh.face_labels`), so no blend of two classes' colours appears. 'completed'
    tints the completed vertices (see :func:`vertex_colors`).
    """
    m = len(mesh.faces)
    if color == "semantic":
        from semantics.palette import PALETTE
        from viz.mesh import face_labels

        if mesh.labels is None:
            raise InputError("the mesh has no per-vertex labels to colour by (a PLY 'label' property); "
                             "use color 'rgb' or 'plain'")
        return np.repeat(PALETTE[face_labels(mesh.labels, mesh.faces)][:, None, :], 3, axis=1)
    if color not in COLOR_MODES:
        raise InputError(f"color must be one of {', '.join(COLOR_MODES)}, got {color!r}")
    if color == "plain":
        return np.broadcast_to(np.array(config.plain_color, np.uint8), (m, 3, 3))
    return vertex_colors(mesh, color, config)[mesh.faces]


def vertex_colors(mesh: Mesh, color: str, config: RenderConfig) -> np.ndarray:
    """(N, 3) uint8 per-vertex RGB of the modes 'rgb' (the mesh's colours, ``config.plain_color``
    without them) and 'completed': the same, with exactly the completed vertices (``observed``
    False) blended ``config.completed_blend`` of the way towards ``config.completed_tint``;
    faces between observed and completed vertices shade from one to the other."""
    n = len(mesh.vertices)
    own = mesh.colors if mesh.colors is not None else np.broadcast_to(np.array(config.plain_color, np.uint8), (n, 3))
    if color != "completed":
        return own
    if mesh.observed is None:
        raise InputError("the mesh has no per-vertex 'observed' property (a PLY 'observed' property, which "
                         "completed meshes carry) to tint its completed surface by; use color 'rgb' or 'plain'")
    tinted = np.array(own, np.float64)
    a = config.completed_blend
    tinted[~mesh.observed] = (1 - a) * tinted[~mesh.observed] + a * np.asarray(config.completed_tint, np.float64)
    return np.rint(tinted).astype(np.uint8)


def face_shading(corners: np.ndarray, camera: Camera, config: RenderConfig) -> np.ndarray:
    """(M,) brightness of the (M, 3, 3) triangles: ambient plus two-sided Lambert from the
    camera-fixed light."""
    v = corners.astype(np.float64)
    normals = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    length = np.linalg.norm(normals, axis=1)
    light = camera.pose[:3, :3] @ np.asarray(config.light_direction, np.float64)
    light /= np.linalg.norm(light)
    with np.errstate(divide="ignore", invalid="ignore"):
        cosine = np.where(length > 0, np.abs(normals @ light) / length, 0.0)
    return config.ambient + config.diffuse * cosine


# --- the OpenGL context -------------------------------------------------------------------------

_probe_result: str | None | bool = False  # False: not probed yet; None: works; str: why not


def _egl_display_works() -> bool:
    """Whether EGL initialises a display the way pyrender asks for one (device enumeration, else
    the default display); checked with ctypes so PyOpenGL is not yet imported."""
    try:
        egl = ctypes.CDLL("libEGL.so.1")
    except OSError:
        return False
    egl.eglGetProcAddress.restype = ctypes.c_void_p
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    egl.eglInitialize.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int)]
    egl.eglTerminate.argtypes = [ctypes.c_void_p]
    query = egl.eglGetProcAddress(b"eglQueryDevicesEXT")
    platform_display = egl.eglGetProcAddress(b"eglGetPlatformDisplayEXT")
    if query and platform_display:
        query_devices = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p),
                                         ctypes.POINTER(ctypes.c_int))(query)
        count = ctypes.c_int(0)
        if not query_devices(0, None, ctypes.byref(count)) or count.value < 1:
            return False
        devices = (ctypes.c_void_p * count.value)()
        query_devices(count.value, devices, ctypes.byref(count))
        index = int(os.environ.get("EGL_DEVICE_ID", "0"))
        if index >= count.value:
            return False
        get_display = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p,
                                       ctypes.c_void_p)(platform_display)
        display = get_display(0x313F, devices[index], None)  # EGL_PLATFORM_DEVICE_EXT
    else:
        egl.eglGetDisplay.restype = ctypes.c_void_p
        egl.eglGetDisplay.argtypes = [ctypes.c_void_p]
        display = egl.eglGetDisplay(None)
    if not display:
        return False
    major, minor = ctypes.c_int(), ctypes.c_int()
    ok = bool(egl.eglInitialize(display, ctypes.byref(major), ctypes.byref(minor)))
    if ok:
        egl.eglTerminate(display)
    return ok


def _osmesa_loads() -> bool:
    from ctypes.util import find_library

    try:
        ctypes.CDLL("libOSMesa.so.8")
        return True
    except OSError:
        return find_library("OSMesa") is not None


def select_platform() -> str:
    """``PYOPENGL_PLATFORM``, set to 'egl' or 'osmesa' (whichever works, EGL first) when unset."""
    chosen = os.environ.get("PYOPENGL_PLATFORM")
    if chosen:
        return chosen
    chosen = "egl" if _egl_display_works() else "osmesa" if _osmesa_loads() else "egl"
    os.environ["PYOPENGL_PLATFORM"] = chosen
    log.info("PYOPENGL_PLATFORM was unset; using %s", chosen)
    return chosen


def _missing_context_message(platform: str, err: BaseException) -> str:
    reason = " ".join(str(err).split()) or type(err).__name__
    return (f"cannot create an offscreen OpenGL context with PYOPENGL_PLATFORM={platform} "
            f"({type(err).__name__}: {reason}); install Mesa's EGL and software driver "
            f"(apt-get install {EGL_PACKAGES}) or OSMesa (apt-get install {OSMESA_PACKAGES}; viz uses it "
            f"when PYOPENGL_PLATFORM is unset and EGL fails, or when it is set to osmesa)")


def offscreen_error() -> str | None:
    """None when an offscreen context can be created here, else why not (checked once)."""
    global _probe_result
    if _probe_result is False:
        try:
            with Renderer() as renderer:
                renderer._context((8, 8), antialias=False)
            _probe_result = None
        except DependencyError as err:
            _probe_result = str(err)
    return _probe_result


def require_offscreen() -> None:
    """Raise DependencyError, naming the packages to install, when no offscreen context can be made."""
    message = offscreen_error()
    if message is not None:
        raise DependencyError(message)


# _single_sample and _share_egl_display patch pyrender's private attributes
# (OffscreenRenderer._renderer and ._platform, Renderer._configure_main_framebuffer, the module's
# glRenderbufferStorageMultisample, EGLPlatform._egl_display, ._egl_context and .delete_context).
# They are tested with pyrender 0.1.45 only, so setup.cfg bounds pyrender to >=0.1.45,<0.1.46: a
# new release may rename them. Check both patches (tests/viz) before widening the bound.
def _single_sample(gl_renderer) -> None:
    """Make pyrender's renderer allocate its 'multisample' framebuffer with 0 samples (pyrender
    0.1.45 hard-codes 4x multisampling and has no switch for it)."""
    import pyrender.renderer as module

    configure = getattr(gl_renderer, "_configure_main_framebuffer", None)
    if configure is None or not hasattr(module, "glRenderbufferStorageMultisample"):
        log.warning("this pyrender version has no framebuffer hook to turn multisampling off; "
                    "images stay anti-aliased")
        return

    def configure_without_msaa():
        multisample = module.glRenderbufferStorageMultisample
        module.glRenderbufferStorageMultisample = lambda target, samples, fmt, w, h: multisample(target, 0, fmt, w, h)
        try:
            configure()
        finally:
            module.glRenderbufferStorageMultisample = multisample

    gl_renderer._configure_main_framebuffer = configure_without_msaa


_live_egl_contexts = 0


def _share_egl_display(platform) -> None:
    """Terminate the EGL display only when its last context goes. pyrender terminates it whenever a
    renderer is deleted, and every renderer on a device shares one display, so deleting one would
    destroy the contexts of all the others."""
    global _live_egl_contexts
    _live_egl_contexts += 1

    def delete_context():
        global _live_egl_contexts
        from OpenGL.EGL import eglDestroyContext, eglTerminate

        if platform._egl_display is None:
            return
        if platform._egl_context is not None:
            eglDestroyContext(platform._egl_display, platform._egl_context)
            platform._egl_context = None
        _live_egl_contexts -= 1
        if _live_egl_contexts == 0:
            eglTerminate(platform._egl_display)
        platform._egl_display = None

    platform.delete_context = delete_context


class Renderer:
    """An offscreen OpenGL context reused across images; use it as a context manager or call
    :meth:`close`. The context is made on the first render and remade only when the
    anti-aliasing setting changes (a new image size only resizes its framebuffers)."""

    def __init__(self):
        self._gl = None
        self._antialias = None

    def _context(self, size: tuple[int, int], antialias: bool):
        if self._gl is not None and self._antialias == bool(antialias):
            self._gl.viewport_width, self._gl.viewport_height = size
            return self._gl
        self.close()
        platform = select_platform()
        try:
            import pyrender

            gl = pyrender.OffscreenRenderer(*size)
        except Exception as err:  # ImportError, AssertionError, ValueError... from pyrender's platforms
            raise DependencyError(_missing_context_message(platform, err)) from err
        if hasattr(gl._platform, "_egl_display"):
            _share_egl_display(gl._platform)
        if not antialias:
            _single_sample(gl._renderer)
        self._gl, self._antialias = gl, bool(antialias)
        return gl

    def render(self, mesh: Mesh, config: RenderConfig | None = None, color: str = "rgb",
               aligned_from_world: np.ndarray | None = None, bounds: np.ndarray | None = None) -> np.ndarray:
        """(H, W, 3) uint8 image of ``mesh``; see :func:`render_mesh`."""
        import pyrender

        config = config or RenderConfig()
        if color not in COLOR_MODES:
            raise InputError(f"color must be one of {', '.join(COLOR_MODES)}, got {color!r}")
        aligned = mesh if aligned_from_world is None else mesh.transformed(aligned_from_world)
        box = np.array(aligned.bounds if bounds is None else bounds, np.float64)
        corners = aligned.vertices[aligned.faces].astype(np.float64)
        rgb = face_corner_colors(aligned, color, config).astype(np.float64) / 255
        cut = ceiling_height(box, config.ceiling_cut)
        if cut is not None:
            corners, rgb = clip_below(corners, rgb, cut)
            box[1, 1] = min(box[1, 1], cut)
        camera = frame_camera(box, config)
        gl = self._context(config.size, config.antialias)

        background = np.append(np.asarray(config.background, np.float32) / 255, 1.0)
        scene = pyrender.Scene(bg_color=background, ambient_light=np.ones(3))
        if len(corners):
            shade = face_shading(corners, camera, config)
            rgb = np.clip(rgb * shade[:, None, None], 0.0, 1.0).reshape(-1, 3).astype(np.float32)
            positions = corners.reshape(-1, 3).astype(np.float32)
            colors = np.concatenate([rgb, np.ones((len(rgb), 1), np.float32)], axis=1)
            primitive = pyrender.Primitive(positions=positions, color_0=colors, mode=pyrender.constants.GLTF.TRIANGLES)
            scene.add(pyrender.Mesh([primitive]))
        scene.add(pyrender.PerspectiveCamera(yfov=camera.yfov, znear=camera.znear, zfar=camera.zfar,
                                             aspectRatio=camera.width / camera.height), pose=camera.pose)
        flags = pyrender.RenderFlags.FLAT
        if not config.cull_back_faces:
            flags |= pyrender.RenderFlags.SKIP_CULL_FACES
        image, _ = gl.render(scene, flags=flags)
        return np.ascontiguousarray(image[:, :, :3], dtype=np.uint8)

    def close(self) -> None:
        """Free the OpenGL context."""
        if self._gl is not None:
            gl, self._gl, self._antialias = self._gl, None, None
            gl.delete()

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def render_mesh(mesh: Mesh, config: RenderConfig | None = None, color: str = "rgb",
                aligned_from_world: np.ndarray | None = None, bounds: np.ndarray | None = None,
                renderer: Renderer | None = None) -> np.ndarray:
    """(H, W, 3) uint8 offscreen image of ``mesh``.

    Args:
        mesh: in the frame that ``aligned_from_world`` maps to the gravity-aligned one.
        config: camera, size, lighting; :class:`RenderConfig` defaults when None.
        color: 'rgb' (vertex colours; ``config.plain_color`` where the mesh has none),
            'semantic' (``semantics.PALETTE`` by vertex label), 'plain', or 'completed' (as 'rgb',
            with the completed surface tinted: :func:`vertex_colors`).
        aligned_from_world: (4, 4) rigid transform into the aligned frame (y up); identity if None.
        bounds: (2, 3) aligned-frame box that the camera frames and the ceiling cut measures from;
            the mesh's own bounds if None. Pass one box to render several meshes from one camera.
        renderer: a :class:`Renderer` to reuse; a temporary one is made and freed if None.
    """
    if renderer is not None:
        return renderer.render(mesh, config, color, aligned_from_world, bounds)
    with Renderer() as temporary:
        return temporary.render(mesh, config, color, aligned_from_world, bounds)

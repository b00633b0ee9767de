"""The GPU side: blendshapes evaluated in the vertex shader, shaded, read back as RGB.

The rig's deltas (positions and normals, d_k and n_k - n0) live in one RGB32F texture,
two texels per vertex per target; the vertex shader adds w_k d_k for the targets whose
weight is non-zero (their indices and weights are uniforms), normalises the blended normal,
applies the head rotation about the rig's pivot and projects. The same shader, with
transform feedback, gives back the deformed vertices so tests can compare them with the
numpy reference (blendshapes.evaluate_cpu).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping

import moderngl
import numpy as np

from .blendshapes import Rig, rotation_matrix
from .context import GLContext, create_context

log = logging.getLogger(__name__)

TEX_W = 4096  # delta texture width (texels); rows as needed
MAX_ACTIVE = 128  # targets blended at once (largest |w| kept beyond that)
FOV_Y = 24.0  # degrees

# Shading per material (blendshapes.MATERIAL_NAMES order): specular, shininess, wrap, rim
_MATERIALS = np.array(
    [
        [0.22, 22.0, 0.45, 1.0],  # skin
        [0.40, 48.0, 0.35, 0.8],  # lips
        [0.55, 160.0, 0.10, 0.3],  # sclera
        [0.70, 220.0, 0.05, 0.1],  # iris
        [0.90, 300.0, 0.00, 0.0],  # pupil
        [0.45, 70.0, 0.20, 0.2],  # teeth
        [0.04, 6.0, 0.50, 0.0],  # mouth interior
        [0.10, 10.0, 0.30, 0.6],  # hair
        [0.04, 6.0, 0.30, 0.2],  # brow
        [0.35, 40.0, 0.40, 0.1],  # tongue
        [0.00, 1.0, 0.00, 0.0],  # lash line
    ],
    np.float32,
)

_DEFORM = """
uniform sampler2D deltas;
uniform int n_verts;
uniform int n_active;
uniform int active_idx[MAX_ACTIVE];
uniform float active_w[MAX_ACTIVE];
uniform mat3 rot;
uniform vec3 pivot;

ivec2 texel(int t) { return ivec2(t % TEX_W, t / TEX_W); }

void deform(in vec3 p0, in vec3 n0, out vec3 p, out vec3 n) {
    p = p0;
    n = n0;
    for (int i = 0; i < n_active; ++i) {
        int t = (active_idx[i] * n_verts + gl_VertexID) * 2;
        float w = active_w[i];
        p += w * texelFetch(deltas, texel(t), 0).xyz;
        n += w * texelFetch(deltas, texel(t + 1), 0).xyz;
    }
    float len = length(n);
    n = len > 1e-12 ? n / len : vec3(0.0, 0.0, 1.0);
    p = rot * (p - pivot) + pivot;
    n = rot * n;
}
"""

_HEADER = f"#version 330\n#define TEX_W {TEX_W}\n#define MAX_ACTIVE {MAX_ACTIVE}\n"

_VS = (
    _HEADER
    + _DEFORM
    + """
uniform mat4 view;
uniform mat4 proj;
in vec3 in_pos;
in vec3 in_normal;
in vec3 in_color;
in float in_mat;
out vec3 v_pos;
out vec3 v_normal;
out vec3 v_color;
flat out int v_mat;
void main() {
    vec3 p, n;
    deform(in_pos, in_normal, p, n);
    vec4 vp = view * vec4(p, 1.0);
    v_pos = vp.xyz;
    v_normal = mat3(view) * n;
    v_color = in_color;
    v_mat = int(in_mat + 0.5);
    gl_Position = proj * vp;
}
"""
)

_FS = """
#version 330
in vec3 v_pos;
in vec3 v_normal;
in vec3 v_color;
flat in int v_mat;
uniform vec4 materials[16];
out vec4 frag;

vec3 aces(vec3 x) {
    return clamp((x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0);
}

void main() {
    vec3 N = normalize(v_normal);
    vec3 V = normalize(-v_pos);
    if (dot(N, V) < 0.0) N = -N;  // two-sided: lids, shells and imported meshes
    vec4 m = materials[v_mat];
    float spec_k = m.x, shin = m.y, wrap = m.z, rim_k = m.w;
    vec3 albedo = v_color;

    const vec3 key_dir = normalize(vec3(-0.55, 0.55, 0.65));
    const vec3 key_col = vec3(1.00, 0.95, 0.88) * 1.55;
    const vec3 fill_dir = normalize(vec3(0.75, 0.05, 0.55));
    const vec3 fill_col = vec3(0.55, 0.65, 0.85) * 0.45;
    const vec3 rim_dir = normalize(vec3(0.3, 0.5, -0.8));
    const vec3 rim_col = vec3(0.9, 0.95, 1.0) * 1.2;

    vec3 c = vec3(0.0);
    float sky = 0.5 + 0.5 * N.y;
    c += albedo * mix(vec3(0.06, 0.05, 0.05), vec3(0.16, 0.17, 0.21), sky);
    float kd = max((dot(N, key_dir) + wrap) / (1.0 + wrap), 0.0);
    float fd = max((dot(N, fill_dir) + wrap) / (1.0 + wrap), 0.0);
    // a touch of red in the wrapped falloff: light scattered under skin
    vec3 scatter = mix(vec3(1.0), vec3(1.0, 0.55, 0.45), wrap * (1.0 - max(dot(N, key_dir), 0.0)));
    c += albedo * key_col * kd * scatter + albedo * fill_col * fd;
    vec3 H = normalize(key_dir + V);
    float norm = (shin + 8.0) / 25.0;
    c += key_col * spec_k * norm * pow(max(dot(N, H), 0.0), shin) * step(0.0, dot(N, key_dir));
    vec3 H2 = normalize(fill_dir + V);
    c += fill_col * spec_k * norm * 0.5 * pow(max(dot(N, H2), 0.0), shin);
    float fres = pow(1.0 - max(dot(N, V), 0.0), 3.0);
    c += rim_col * rim_k * fres * max(dot(N, rim_dir) + 0.6, 0.0) * 0.35;
    frag = vec4(pow(aces(c), vec3(1.0 / 2.2)), 1.0);
}
"""

_BG_VS = """
#version 330
out vec2 uv;
void main() {
    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    uv = p;
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
"""

_BG_FS = """
#version 330
in vec2 uv;
uniform vec3 top;
uniform vec3 bottom;
uniform float aspect;
out vec4 frag;
void main() {
    vec3 c = mix(bottom, top, uv.y);
    vec2 d = (uv - vec2(0.5, 0.55)) * vec2(aspect, 1.0);
    c *= 1.0 - 0.55 * smoothstep(0.25, 1.1, length(d));
    frag = vec4(c, 1.0);
}
"""

_FXAA_FS = """
#version 330
in vec2 uv;
uniform sampler2D scene;
uniform vec2 inv;
out vec4 frag;
// FXAA (the well-known "lite" variant of Lottes' algorithm): blur along the local edge
void main() {
    const vec3 L = vec3(0.299, 0.587, 0.114);
    vec3 nw = texture(scene, uv + vec2(-1.0, -1.0) * inv).rgb;
    vec3 ne = texture(scene, uv + vec2(1.0, -1.0) * inv).rgb;
    vec3 sw = texture(scene, uv + vec2(-1.0, 1.0) * inv).rgb;
    vec3 se = texture(scene, uv + vec2(1.0, 1.0) * inv).rgb;
    vec3 m = texture(scene, uv).rgb;
    float lnw = dot(nw, L), lne = dot(ne, L), lsw = dot(sw, L), lse = dot(se, L), lm = dot(m, L);
    float lmin = min(lm, min(min(lnw, lne), min(lsw, lse)));
    float lmax = max(lm, max(max(lnw, lne), max(lsw, lse)));
    vec2 dir = vec2(-((lnw + lne) - (lsw + lse)), (lnw + lsw) - (lne + lse));
    float reduce = max((lnw + lne + lsw + lse) * (0.25 / 8.0), 1.0 / 128.0);
    float rcp = 1.0 / (min(abs(dir.x), abs(dir.y)) + reduce);
    dir = clamp(dir * rcp, vec2(-8.0), vec2(8.0)) * inv;
    vec3 a = 0.5 * (texture(scene, uv + dir * (1.0 / 3.0 - 0.5)).rgb
                    + texture(scene, uv + dir * (2.0 / 3.0 - 0.5)).rgb);
    vec3 b = a * 0.5 + 0.25 * (texture(scene, uv - dir * 0.5).rgb
                               + texture(scene, uv + dir * 0.5).rgb);
    float lb = dot(b, L);
    frag = vec4((lb < lmin || lb > lmax) ? a : b, 1.0);
}
"""

ANTIALIAS = ("auto", "msaa", "fxaa", "none")
SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast")

_TF_VS = (
    _HEADER
    + _DEFORM
    + """
in vec3 in_pos;
in vec3 in_normal;
out vec3 tf_pos;
out vec3 tf_normal;
void main() { deform(in_pos, in_normal, tf_pos, tf_normal); }
"""
)


def perspective(fov_y: float, aspect: float, near: float, far: float) -> np.ndarray:
    f = 1.0 / math.tan(math.radians(fov_y) / 2)
    return np.array(
        [
            [f / aspect, 0, 0, 0],
            [0, f, 0, 0],
            [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
            [0, 0, -1, 0],
        ],
        np.float32,
    )


def _gl_mat(m: np.ndarray) -> bytes:
    return np.ascontiguousarray(np.asarray(m, np.float32).T).tobytes()


class Renderer:
    """Renders one rig offscreen. Create, use and release it in one thread."""

    def __init__(
        self,
        rig: Rig,
        size: tuple[int, int] = (640, 480),
        backend: str = "auto",
        samples: int = 4,
        gl: GLContext | None = None,
        antialias: str = "auto",
        background: tuple[tuple[float, float, float], tuple[float, float, float]] = (
            (0.20, 0.23, 0.28),
            (0.06, 0.06, 0.08),
        ),
    ) -> None:
        if antialias not in ANTIALIAS:
            raise ValueError(f"antialias {antialias!r}: expected one of {', '.join(ANTIALIAS)}")
        self.gl = gl if gl is not None else create_context(backend)
        self._own_gl = gl is None
        self.ctx: moderngl.Context = self.gl.ctx
        self.background = background
        self._warned_active = False
        ctx = self.ctx
        self.prog = ctx.program(vertex_shader=_VS, fragment_shader=_FS)
        self.tf_prog = ctx.program(vertex_shader=_TF_VS, varyings=("tf_pos", "tf_normal"))
        self.bg_prog = ctx.program(vertex_shader=_BG_VS, fragment_shader=_BG_FS)
        self.bg_vao = ctx.vertex_array(self.bg_prog, [])
        mats = np.zeros((16, 4), np.float32)
        mats[: len(_MATERIALS)] = _MATERIALS
        self._set(self.prog, "materials", mats.tobytes())
        if antialias == "auto":
            # MSAA costs a software rasteriser several times the frame; FXAA is one pass
            soft = any(n in self.gl.renderer.lower() for n in SOFTWARE_RENDERERS)
            antialias = "fxaa" if soft else "msaa"
        self.samples = min(max(int(samples), 0), int(ctx.max_samples))
        if antialias == "msaa" and self.samples <= 1:
            antialias = "none"
        self.antialias = antialias
        self.fxaa_prog = ctx.program(vertex_shader=_BG_VS, fragment_shader=_FXAA_FS)
        self.fxaa_vao = ctx.vertex_array(self.fxaa_prog, [])
        self._set(self.fxaa_prog, "scene", 1)
        self._fbos: list[moderngl.Framebuffer] = []
        self.rig: Rig | None = None
        self.set_rig(rig)
        self.resize(size)

    # -- set-up -----------------------------------------------------------------------

    @staticmethod
    def _set(prog: moderngl.Program, name: str, data: bytes | int | float) -> None:
        if name in prog:  # the compiler drops unused uniforms
            uniform = prog[name]
            assert isinstance(uniform, moderngl.Uniform)
            if isinstance(data, bytes):
                uniform.write(data)
            else:
                uniform.value = data

    def set_rig(self, rig: Rig) -> None:
        ctx = self.ctx
        self._release_rig()
        self.rig = rig
        n, k = rig.vertex_count, len(rig.shape_names)
        assert rig.normals is not None and rig.colors is not None and rig.materials is not None
        assert rig.normal_deltas is not None
        verts = np.hstack([rig.positions, rig.normals, rig.colors, rig.materials[:, None]])
        self.vbo = ctx.buffer(np.ascontiguousarray(verts, np.float32).tobytes())
        self.ibo = ctx.buffer(np.ascontiguousarray(rig.faces, np.uint32).tobytes())
        self.vao = ctx.vertex_array(
            self.prog,
            [(self.vbo, "3f 3f 3f 1f", "in_pos", "in_normal", "in_color", "in_mat")],
            index_buffer=self.ibo,
            index_element_size=4,
        )
        self.tf_vao = ctx.vertex_array(
            self.tf_prog, [(self.vbo, "3f 3f 16x", "in_pos", "in_normal")]
        )
        texels = max(k * n * 2, 1)
        rows = (texels + TEX_W - 1) // TEX_W
        if rows > int(ctx.info.get("GL_MAX_TEXTURE_SIZE", 16384)):
            raise ValueError(f"{rig.name}: {k} targets x {n} vertices do not fit a texture")
        data = np.zeros((rows * TEX_W, 3), np.float32)
        if k:
            inter = np.stack([rig.deltas, rig.normal_deltas], axis=2)  # (K, N, 2, 3)
            data[: k * n * 2] = inter.reshape(-1, 3)
        self.tex = ctx.texture((TEX_W, rows), 3, data.tobytes(), dtype="f4")
        self.tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.tex.repeat_x = self.tex.repeat_y = False
        for prog in (self.prog, self.tf_prog):
            self._set(prog, "deltas", 0)
            self._set(prog, "n_verts", n)
            self._set(prog, "pivot", np.asarray(rig.pivot, np.float32).tobytes())
        self._frame_rig(rig)

    def _frame_rig(self, rig: Rig) -> None:
        lo, hi = rig.bounds()
        view_hint = getattr(rig, "view", None)
        if view_hint is not None:
            center, half_h = np.asarray(view_hint[0], np.float32), float(view_hint[1])
        else:
            center = (lo + hi) / 2
            half_h = max(float(hi[1] - lo[1]) / 2, 1e-6) * 1.08
        self._center = center
        self._half_h = half_h
        self._half_w = float(hi[0] - lo[0]) / 2 * 1.08
        self._depth = float(hi[2] - lo[2]) / 2 + 1e-6

    def resize(self, size: tuple[int, int]) -> None:
        w, h = int(size[0]), int(size[1])
        if w < 1 or h < 1:
            raise ValueError(f"size {w}x{h}: expected positive width and height")
        for fbo in self._fbos:
            for att in (*fbo.color_attachments, fbo.depth_attachment):
                if att is not None:
                    att.release()
            fbo.release()
        ctx = self.ctx
        self.size = (w, h)
        self.scene_tex = None
        if self.antialias == "msaa":
            # draw multisampled, resolve into self.fbo
            self.ms_fbo = ctx.framebuffer(
                color_attachments=[ctx.renderbuffer((w, h), 4, samples=self.samples)],
                depth_attachment=ctx.depth_renderbuffer((w, h), samples=self.samples),
            )
            self.fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer((w, h), 4)])
            self._fbos = [self.ms_fbo, self.fbo]
        elif self.antialias == "fxaa":
            # draw into a texture, FXAA pass into self.fbo
            self.scene_tex = ctx.texture((w, h), 4)
            self.scene_tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            self.scene_tex.repeat_x = self.scene_tex.repeat_y = False
            self.ms_fbo = ctx.framebuffer(
                color_attachments=[self.scene_tex], depth_attachment=ctx.depth_renderbuffer((w, h))
            )
            self.fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer((w, h), 4)])
            self._fbos = [self.ms_fbo, self.fbo]
            self._set(self.fxaa_prog, "inv", np.array([1 / w, 1 / h], np.float32).tobytes())
        else:
            self.fbo = ctx.framebuffer(
                color_attachments=[ctx.renderbuffer((w, h), 4)],
                depth_attachment=ctx.depth_renderbuffer((w, h)),
            )
            self.ms_fbo = self.fbo
            self._fbos = [self.fbo]
        aspect = w / h
        # fit the rig's height, or its width on a narrow frame
        half_h = max(self._half_h, self._half_w / aspect)
        dist = half_h / math.tan(math.radians(FOV_Y) / 2) + self._depth
        view = np.eye(4, dtype=np.float32)
        view[:3, 3] = -self._center - np.array([0, 0, dist], np.float32)
        proj = perspective(
            FOV_Y, aspect, max(dist - 4 * self._depth, dist * 0.05), dist + 4 * self._depth
        )
        self._set(self.prog, "view", _gl_mat(view))
        self._set(self.prog, "proj", _gl_mat(proj))
        self._set(self.bg_prog, "aspect", float(aspect))

    # -- per frame --------------------------------------------------------------------

    def _upload_pose(
        self,
        prog: moderngl.Program,
        weights: Mapping[str, float] | np.ndarray,
        rotation: tuple[float, float, float],
    ) -> None:
        rig = self.rig
        assert rig is not None
        w = (
            rig.weight_vector(weights)
            if isinstance(weights, Mapping)
            else np.asarray(weights, np.float32)
        )
        active = np.flatnonzero(np.abs(w) > 1e-7)
        if len(active) > MAX_ACTIVE:
            if not self._warned_active:
                log.warning("%d targets active; blending the %d largest", len(active), MAX_ACTIVE)
                self._warned_active = True
            active = active[np.argsort(-np.abs(w[active]))[:MAX_ACTIVE]]
        idx = np.zeros(MAX_ACTIVE, np.int32)
        ws = np.zeros(MAX_ACTIVE, np.float32)
        idx[: len(active)] = active
        ws[: len(active)] = w[active]
        self._set(prog, "n_active", int(len(active)))
        self._set(prog, "active_idx", idx.tobytes())
        self._set(prog, "active_w", ws.tobytes())
        self._set(prog, "rot", _gl_mat(rotation_matrix(*rotation)))

    def render(
        self,
        weights: Mapping[str, float] | np.ndarray | None = None,
        rotation: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> np.ndarray:
        """One frame: (H, W, 3) uint8 RGB, top row first."""
        ctx = self.ctx
        self._upload_pose(self.prog, weights if weights is not None else {}, rotation)
        self.ms_fbo.use()
        ctx.viewport = (0, 0, *self.size)
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        top, bottom = self.background
        self._set(self.bg_prog, "top", np.asarray(top, np.float32).tobytes())
        self._set(self.bg_prog, "bottom", np.asarray(bottom, np.float32).tobytes())
        self.ms_fbo.clear(0.0, 0.0, 0.0, 1.0, depth=1.0)
        self.bg_vao.render(moderngl.TRIANGLES, vertices=3)
        ctx.enable(moderngl.DEPTH_TEST)
        self.tex.use(0)
        self.vao.render(moderngl.TRIANGLES)
        if self.antialias == "msaa":
            ctx.copy_framebuffer(self.fbo, self.ms_fbo)
        elif self.antialias == "fxaa":
            ctx.disable(moderngl.DEPTH_TEST)
            self.fbo.use()
            assert self.scene_tex is not None  # made with the fxaa framebuffers
            self.scene_tex.use(1)
            self.fxaa_vao.render(moderngl.TRIANGLES, vertices=3)
        w, h = self.size
        raw = self.fbo.read(components=3, alignment=1)
        return np.frombuffer(raw, np.uint8).reshape(h, w, 3)[::-1].copy()

    def deform(
        self,
        weights: Mapping[str, float] | np.ndarray,
        rotation: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> tuple[np.ndarray, np.ndarray]:
        """The GPU's own deformed vertices through transform feedback: (positions,
        normals), (N, 3) float32 each, rotated, before projection."""
        rig = self.rig
        assert rig is not None
        n = rig.vertex_count
        self._upload_pose(self.tf_prog, weights, rotation)
        out = self.ctx.buffer(reserve=n * 6 * 4)
        try:
            # a complete framebuffer must be bound even with rasterizer discard: a surfaceless
            # EGL context has none by default and drops the draw
            self.fbo.use()
            self.tex.use(0)
            self.tf_vao.transform(out, mode=moderngl.POINTS, vertices=n)
            data = np.frombuffer(out.read(), np.float32).reshape(n, 6)
        finally:
            out.release()
        return data[:, :3].copy(), data[:, 3:].copy()

    def _release_rig(self) -> None:
        for name in ("vao", "tf_vao", "vbo", "ibo", "tex"):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.release()
                setattr(self, name, None)

    def release(self) -> None:
        self._release_rig()
        if self._own_gl:
            self.gl.release()


def render_once(
    rig: Rig,
    weights: Mapping[str, float] | None = None,
    rotation: tuple[float, float, float] = (0.0, 0.0, 0.0),
    size: tuple[int, int] = (640, 480),
    backend: str = "auto",
    samples: int = 4,
    antialias: str = "msaa",
) -> np.ndarray:
    r = Renderer(rig, size, backend, samples, antialias=antialias)
    try:
        return r.render(weights or {}, rotation)
    finally:
        r.release()

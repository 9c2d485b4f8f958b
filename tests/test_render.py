"""Offscreen render path: camera presets, topology checks, strip, and real frames (EGL/X)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

from memorytalker.errors import ExportError
from memorytalker.media import render
from memorytalker.model.inference import InferenceResult, Overrides
from memorytalker.testing import uv_sphere
from memorytalker.utils.progress import CallbackProgress, Cancelled


def make_result(verts: np.ndarray, template: np.ndarray, n_slots: int = 6, fps: float = 30.0,
                seed: int = 0) -> InferenceResult:
    """A real InferenceResult with random internals around given vertices (T, V, 3)."""
    rng = np.random.default_rng(seed)
    t = verts.shape[0]
    logits = rng.normal(size=(t, n_slots)).astype(np.float32)
    ka = np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
    mem = rng.normal(size=(n_slots, 4)).astype(np.float32)
    w = rng.uniform(0.2, 1.5, n_slots).astype(np.float32)
    return InferenceResult(
        vertices=verts.astype(np.float32), template=template.astype(np.float32), fps=fps,
        content_logits=logits, key_address=ka.astype(np.float32),
        style_features=rng.normal(size=n_slots).astype(np.float32),
        predicted_style_weights=w, style_weights=w, predicted_style_scale=1.0, style_scale=1.0,
        stylised_memory=mem * w[:, None], generic_memory=mem, retrieved=ka @ (mem * w[:, None]),
        generic_retrieved=ka @ mem, value_address=None, overrides=Overrides(), timings={})


def moving_sphere(t: int = 6, amp: float = 0.03):
    """A sphere whose front (z > 0) half moves up over ``t`` frames."""
    v, f = uv_sphere()
    verts = np.repeat(v[None], t, axis=0)
    front = v[:, 2] > 0
    verts[:, front, 1] += np.linspace(0.0, amp, t)[:, None]
    return verts, v, f


# -- no rendering needed -----------------------------------------------------------------------

BOUNDS = (-0.08, 0.08, -0.12, 0.12, -0.1, 0.1)


def test_camera_presets_directions_and_distances():
    front = camera_pos = render.camera_position("front", BOUNDS)
    pos, focal, up = camera_pos
    d = np.subtract(pos, focal)
    assert up == (0.0, 1.0, 0.0)
    assert abs(d[0]) < 1e-9 and abs(d[1]) < 1e-9 and d[2] > 0.2  # on +Z, looking at the face
    pos_s, focal_s, _ = render.camera_position("side", BOUNDS)
    ds = np.subtract(pos_s, focal_s)
    assert ds[0] > 0.2 and abs(ds[2]) < 1e-9
    pos_q, focal_q, _ = render.camera_position("three_quarter", BOUNDS)
    dq = np.subtract(pos_q, focal_q)
    assert dq[0] > 0 and dq[2] > dq[0] and dq[1] > 0  # 35 deg azimuth, a little above
    lips = (0.0, -0.066, 0.08)
    pos_m, focal_m, _ = render.camera_position("mouth", BOUNDS, mouth_center=lips)
    assert np.allclose(focal_m, lips)
    assert np.linalg.norm(np.subtract(pos_m, focal_m)) < np.linalg.norm(d) / 1.5
    # a wide pane does not need to move back for the height; a narrow one does
    assert np.linalg.norm(np.subtract(render.camera_position("front", BOUNDS, aspect=0.3)[0],
                                      front[1])) > np.linalg.norm(d)
    with pytest.raises(ExportError, match="unknown camera preset"):
        render.camera_position("top", BOUNDS)
    assert set(render.CAMERA_PRESETS) == {"front", "three_quarter", "side", "mouth"}


def test_vertex_normals_point_outward_on_a_sphere():
    v, f = uv_sphere()
    n = render.vertex_normals(v, f)
    assert n.shape == v.shape and n.dtype == np.float32
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    radial = v / np.linalg.norm(v, axis=1, keepdims=True)
    assert np.min(np.sum(n * radial, axis=1)) > 0.9


def test_check_topology_rejects_mismatches():
    verts, v, f = moving_sphere()
    a = make_result(verts, v)
    b = make_result(verts[:, :-5], v[:-5])
    assert render.check_topology([a, a], f).shape == f.shape
    with pytest.raises(ExportError, match="clip 2 has .* vertices"):
        render.check_topology([a, b], f)
    # one face array per clip: each clip on its own mesh (issue 22)
    few = np.array([[0, 1, 2], [0, 2, 3]])
    sphere, quad = render.check_topology([a, make_result(verts[:, :4], v[:4])], [f, few])
    assert sphere.shape == f.shape and quad.tolist() == few.tolist()
    with pytest.raises(ExportError, match="clip 2: triangles index"):
        render.check_topology([a, b], [f, f])
    with pytest.raises(ExportError, match="clip 2: no mesh triangles"):
        render.check_topology([a, b], [f, None])
    bad = f.copy()
    bad[0, 0] = v.shape[0]
    with pytest.raises(ExportError, match="triangles index"):
        render.check_topology([a], bad)
    with pytest.raises(ExportError, match="nothing to render"):
        render.check_topology([], f)
    from memorytalker.utils.timeline import common_length

    assert common_length(np.shape(r.vertices)[0] for r in [a, make_result(verts[:3], v)]) == verts.shape[0]


def test_internals_strip_shows_the_key_address_and_a_playhead():
    verts, v, f = moving_sphere(t=40)
    r = make_result(verts, v, n_slots=5)
    strip = render.InternalsStrip(r, 200, 48, window_s=1.0)
    a, b = strip.frame(0), strip.frame(20)
    assert a.shape == (48, 200, 3) and a.dtype == np.uint8
    col = strip._pad + strip._playhead
    assert np.all(a[10:30, col] == (220, 40, 40))  # playhead
    assert not np.array_equal(a, b)  # the window moves with the frame
    assert np.array_equal(strip.frame(10_000), strip.frame(39))  # clamped


def test_probe_turns_a_gl_crash_into_an_export_error(monkeypatch):
    # OSMesa without libosmesa6 segfaults in VTK: the subprocess probe must catch it
    monkeypatch.setenv("VTK_DEFAULT_OPENGL_WINDOW", "vtkOSOpenGLRenderWindow")
    result = render._run_probe(60.0)
    if result is True:
        pytest.skip("OSMesa is installed here, so this window type does not crash")
    assert isinstance(result, ExportError)
    msg = str(result)
    assert "offscreen rendering unavailable" in msg and "apt-get install libegl1" in msg
    assert "\x1b[" not in msg


# -- real rendering ----------------------------------------------------------------------------


def test_frames_follow_the_vertices(gl):
    verts, v, f = moving_sphere(t=4)
    verts = np.concatenate([verts, verts[-1:]])  # last frame repeated
    frames = list(render.render_frames([make_result(verts, v)], f, 96, 80))
    assert len(frames) == 5 and frames[0].shape == (80, 96, 3) and frames[0].dtype == np.uint8
    # the render-before-screenshot pitfall: moved vertices must change the pixels
    for t in range(1, 4):
        assert np.abs(frames[t].astype(int) - frames[0]).sum() > 0, t
    assert np.array_equal(frames[3], frames[4])  # same vertices -> same image
    # the face is visible and lit: the centre is not background, shading varies
    bg = frames[0][0, 0].astype(int)
    centre = frames[0][30:50, 38:58].astype(int)
    assert np.abs(centre - bg).sum(axis=2).mean() > 20
    assert centre.std() > 1.0


def test_camera_presets_give_different_images(gl):
    verts, v, f = moving_sphere(t=1)
    verts = verts.copy()
    verts[0, :, 0] *= 1.3  # not rotationally symmetric
    r = make_result(verts, v)
    imgs = {c: next(iter(render.render_frames([r], f, 80, 64, c))) for c in render.CAMERA_PRESETS}
    names = list(imgs)
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            assert not np.array_equal(imgs[names[i]], imgs[names[j]]), (names[i], names[j])


def test_side_by_side_width_clock_and_strip(gl):
    verts, v, f = moving_sphere(t=5)
    long_r, short_r = make_result(verts, v), make_result(verts[:2], v, seed=1)
    frames = list(render.render_frames([long_r, short_r], f, 64, 48, labels=["a", "b"],
                                       internals_strip=True, strip_height=20))
    assert len(frames) == 5
    assert frames[0].shape == (48 + 20, 2 * 64, 3)
    # the short clip holds its last frame: its pane stops changing after frame 1 but for
    # the "ended" note, top right, from frame 2 on
    right = [fr[:48, 64:] for fr in frames]
    assert np.array_equal(right[2], right[4])
    note = np.any(right[1] != right[2], axis=2)
    rows, cols = np.nonzero(note)
    assert note.sum() > 10 and rows.max() < 20 and cols.max() > 48, (rows, cols)
    assert not np.array_equal(frames[1][:48, :64], frames[4][:48, :64])
    with pytest.raises(ExportError, match="at most 4"):
        next(iter(render.render_frames([long_r] * 5, f, 32, 32)))


def test_panes_on_their_own_meshes_and_a_ground_truth_strip(gl):
    """Side by side on two meshes (a sphere and a coarser one, each framed on its own
    template), a ground truth (no internals: an empty strip) beside a prediction's strip."""
    from memorytalker.studio.compare import GroundTruthClip

    verts, v, f = moving_sphere(t=3)
    v2, f2 = uv_sphere(nu=8, nv=5, r=0.05)
    coarse = GroundTruthClip(np.repeat(v2[None], 3, 0).astype(np.float32), v2, 30.0)
    frames = list(render.render_frames([make_result(verts, v), coarse], [f, f2], 64, 48,
                                       internals_strip=True, strip_height=20))
    assert len(frames) == 3 and frames[0].shape == (48 + 20, 128, 3)
    bg = frames[0][0, 0].astype(int)
    for half in (frames[0][:48, :64], frames[0][:48, 64:]):
        drawn = np.abs(half.astype(int) - bg).sum(axis=2) > 30
        assert 0.15 < drawn.mean() < 0.9            # each head fills its pane alike
    assert np.all(frames[0][48:, 64:] == 250)       # the ground truth's strip is empty
    assert frames[0][48:, :64].std() > 5            # the prediction's is drawn


def test_displacement_scalars_colour_the_moving_part(gl):
    verts, v, f = moving_sphere(t=2, amp=0.01)
    frames = list(render.render_frames([make_result(verts, v)], f, 96, 96, scalars=True,
                                       clim=(0.0, 10.0)))
    # frame 0: no displacement -> the lowest colour of viridis (dark purple) over the face
    c0 = frames[0][40:56, 40:56].reshape(-1, 3).astype(int)
    assert np.median(c0[:, 2]) > np.median(c0[:, 1])  # blue > green: purple
    assert not np.array_equal(frames[0], frames[1])


def test_scene_updates_in_place_and_validates(gl):
    verts, v, f = moving_sphere(t=2)
    p = render.make_offscreen_plotter(64, 64)
    try:
        scene = render.FaceScene(p, v, f, scalars=True)
        actors = len(p.renderer.actors)
        vtk_points = scene.mesh.GetPoints()
        mapper_input = scene.actor.mapper.GetInput()
        scene.set_vertices(verts[1])
        scene.set_scalars(np.ones(v.shape[0]))
        assert len(p.renderer.actors) == actors  # nothing re-added
        assert np.allclose(scene.mesh.points, verts[1])
        assert scene.mesh.GetPoints() is vtk_points  # the same VTK points, updated
        assert scene.actor.mapper.GetInput() is mapper_input
        assert np.allclose(np.asarray(mapper_input.GetPoints().GetData()), verts[1])
        img = render.grab_frame(p)
        assert img.shape == (64, 64, 3)
        assert np.array_equal(img, p.screenshot(return_img=True))  # same pixels, same way up
        scene.set_vertices(verts[0])
        assert not np.array_equal(render.grab_frame(p), img)  # re-rendered, not stale
        with pytest.raises(ExportError, match="do not match"):
            scene.set_vertices(verts[1][:-1])
        with pytest.raises(ExportError, match="scalars for"):
            scene.set_scalars(np.ones(3))
    finally:
        p.close()


def test_render_frames_can_be_cancelled(gl):
    verts, v, f = moving_sphere(t=6)
    ev = threading.Event()
    seen = []

    def cb(done, total, label):
        seen.append(done)
        if done >= 2:
            ev.set()

    prog = CallbackProgress(cb, ev)
    prog.start(6, "render")
    with pytest.raises(Cancelled):
        for _ in render.render_frames([make_result(verts, v)], f, 32, 32, progress=prog):
            pass
    assert max(seen) == 2


def test_follow_window_pages_with_the_playhead():
    from memorytalker.utils.timeline import follow_window

    assert follow_window(0, 10, 5, 60) == (0, 10)              # inside: unchanged
    assert follow_window(0, 10, 9.5, 60) == (8.5, 18.5)        # past the margin: next page
    assert follow_window(20, 30, 3, 60) == (0, 10)             # jumped back: centred, clamped
    assert follow_window(0, 10, 30, 60) == (25, 35)            # a seek: the playhead centred
    assert follow_window(20, 30, 20.5, 60) == (11.5, 21.5)     # stepping back: previous page
    assert follow_window(0, 10, 0.2, 60) == (0, 10)            # the start is not a margin
    assert follow_window(40, 50, 59.9, 60) == (50, 60)         # clamped to the end
    assert follow_window(50, 60, 59.9, 60) == (50, 60)
    assert follow_window(0, 10, 3, 6) == (0, 6)                # a short clip: all of it


def test_labelled_strip_names_slots_time_and_pane_colour():
    verts, v, f = moving_sphere(t=60)
    r = make_result(verts, v, n_slots=8)
    names = [f"p{i}" for i in range(8)]
    plain = render.InternalsStrip(r, 300, 100)
    strip = render.InternalsStrip(r, 300, 100, labelled=True, slot_labels=names, color="#d62728")
    assert strip.labelled and not plain.labelled
    a, b = strip.frame(5), strip.frame(45)
    assert a.shape == plain.frame(5).shape == (100, 300, 3)
    assert np.all(a[0:4, :] == (214, 39, 40))               # the pane's colour band
    assert strip._x0 > plain._x0 and strip._y0 > plain._y0  # room for the slot names and titles
    left = a[strip._y0:strip._y0 + strip._inner_h, :strip._x0 - 2]
    assert (left < 128).any()                               # slot names drawn in the margin
    below = slice(strip._y0 + strip._inner_h + 1, 100)
    assert not np.array_equal(a[below], b[below])           # the current time under the playhead
    assert np.array_equal(strip.frame(10_000), strip.frame(59))
    tiny = render.InternalsStrip(r, 120, 40, labelled=True)  # no room: unlabelled
    assert not tiny.labelled and np.array_equal(tiny.frame(3), render.InternalsStrip(r, 120, 40).frame(3))


@pytest.mark.parametrize("lighting", render.LIGHTING_STYLES)
def test_per_vertex_lighting_matches_vtks_own_per_pixel_lighting(gl, lighting):
    """FaceScene lights the face per vertex (render.vertex_lighting); the image stays within
    a grey level or two of VTK's shader lighting the same mesh per pixel, camera moves
    included (the colours follow the camera, not only the points)."""
    from memorytalker.media.face import load_face_asset

    asset = load_face_asset()
    v = np.asarray(asset.neutral, np.float32)
    tri = np.asarray(asset.triangles)
    p = render.make_offscreen_plotter(320, 240, lighting=lighting)
    try:
        scene = render.FaceScene(p, v, tri, camera="three_quarter")
        assert not scene.actor.GetProperty().GetLighting()
        vtk_lit = render.make_offscreen_plotter(320, 240, lighting=lighting)
        ref = render.FaceScene(vtk_lit, v, tri, camera="three_quarter", shading="flat")
        ref.actor.prop.interpolation = "phong"                 # VTK lights every pixel
        ref.actor.mapper.SetInputData(scene.mesh)              # the same mesh and normals
        for preset in ("three_quarter", "front"):
            scene.set_camera(preset)
            ref.set_camera(preset)
            ours, theirs = render.grab_frame(p), render.grab_frame(vtk_lit)
            face = (theirs != theirs[0, 0]).any(axis=2)
            assert face.mean() > 0.1
            diff = np.abs(ours.astype(int) - theirs.astype(int))[face]
            assert diff.mean() < 2.5, (preset, diff.mean())
            assert np.percentile(diff, 90) <= 6
        vtk_lit.close()
    finally:
        p.close()


def test_a_scene_without_lights_shows_its_colour_maps_colours(gl):
    """With no light on (``plotter.clear()`` removes them) VTK does not light at all: the
    colour-mapped face shows its colour bar's colours. The per-vertex lighting did ambient
    only, and the slot inspector's face came out near black at 0 mm (pale yellow)."""
    from memorytalker.media.face import load_face_asset

    asset = load_face_asset()
    v = np.asarray(asset.neutral, np.float32)
    tri = np.asarray(asset.triangles)
    p = render.make_offscreen_plotter(320, 240)
    vtk_lit = render.make_offscreen_plotter(320, 240)
    try:
        p.clear()
        vtk_lit.clear()
        assert p.renderer.GetLights().GetNumberOfItems() == 0
        scene = render.FaceScene(p, v, tri, scalars=True, clim=(0.0, 5.0), cmap="YlOrRd")
        ref = render.FaceScene(vtk_lit, v, tri, scalars=True, clim=(0.0, 5.0), cmap="YlOrRd",
                               shading="flat")
        scene.set_scalars(np.zeros(len(v)))
        ref.set_scalars(np.zeros(len(v)))
        ours, theirs = render.grab_frame(p), render.grab_frame(vtk_lit)
        face = (theirs != theirs[0, 0]).any(axis=2)
        assert face.mean() > 0.1
        rgb = [0.0, 0.0, 0.0]
        scene.actor.mapper.lookup_table.GetColor(0.0, rgb)          # the colour bar at 0 mm
        want = np.round(np.asarray(rgb) * 255)
        assert np.abs(ours[face].astype(float) - want).max() <= 2
        assert np.abs(ours.astype(int) - theirs.astype(int))[face].max() <= 2
    finally:
        p.close()
        vtk_lit.close()


@pytest.mark.slow
def test_an_interrupt_while_lighting_reaches_the_caller_of_render(gl, tmp_path):
    """A Ctrl-C (KeyboardInterrupt) that lands in the lighting observer, inside VTK's
    Render(), reaches the Python code that rendered, so export cleanup runs; VTK itself would
    end the process with status 1 ("Caught a Ctrl-C within python"). In a subprocess: that
    exit would take the test runner with it."""
    import subprocess
    import sys

    code = (
        "import numpy as np\n"
        "from memorytalker.media import render\n"
        "from memorytalker.testing import uv_sphere\n"
        "v, f = uv_sphere(12, 16)\n"
        "p = render.make_offscreen_plotter(64, 64, probe=False)\n"
        "scene = render.FaceScene(p, v, f)\n"
        "render.grab_frame(p)\n"
        "def interrupted(*a, **k):\n"
        "    raise KeyboardInterrupt('interrupted by SIGINT')\n"
        "lighting, render.vertex_lighting = render.vertex_lighting, interrupted\n"
        "scene.set_vertices(v * 1.01)\n"
        "try:\n"
        "    render.grab_frame(p)\n"
        "except KeyboardInterrupt as err:\n"
        "    print('caught:', err)\n"
        "render.vertex_lighting = lighting\n"
        "render.grab_frame(p)\n"          # nothing left pending: the next frame renders
        "print('next frame ok')\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "caught: interrupted by SIGINT" in proc.stdout
    assert "next frame ok" in proc.stdout


def test_an_export_render_holds_the_gl_lock(gl):
    """Every off-screen render of an export holds ``GL_LOCK`` (the studio's views render on
    the GUI thread meanwhile; without it a render in each thread at once crashed)."""
    p = render.make_offscreen_plotter(64, 48)
    owned = []
    p.ren_win.AddObserver("StartEvent", lambda *a: owned.append(render.GL_LOCK._is_owned()))
    try:
        render.grab_frame(p)
        render.grab_frame(p)
    finally:
        p.close()
    assert owned == [True, True] and not render.GL_LOCK._is_owned()


def _reference_frame(jaw: float) -> np.ndarray:
    """The bundled face with its jaw open by ``jaw`` and a left smile, as the export renders
    it (160x200, default camera, lighting and smooth shading)."""
    from memorytalker.media.face import load_face_asset

    face = load_face_asset()
    w = np.zeros(face.n_blendshapes, np.float32)
    w[face.blendshape_index("jawOpen")] = jaw
    w[face.blendshape_index("mouthSmileLeft")] = 0.3
    clip = make_result(face.blend(w[None]), face.neutral)
    return next(iter(render.render_frames([clip], face.triangles, 160, 200))).astype(int)


def test_the_render_path_matches_its_reference_image(gl):
    """The export's (and, by test_render_parity, the studio's) render of a fixed frame against
    tests/data/render_reference.png, within a tolerance (another machine's rasteriser may move
    a few edge pixels): mean difference <= 0.35 grey levels, <= 0.25% of the pixels off by more
    than 24. The same frame with the jaw 0.05 less open is outside it (0.56, 0.38% when the
    reference was made), so the test sees a change of that size."""
    from PIL import Image

    ref = np.asarray(Image.open(Path(__file__).parent / "data" / "render_reference.png")).astype(int)

    def off(img: np.ndarray) -> tuple[float, float]:
        d = np.abs(img - ref).max(axis=2)
        return float(d.mean()), float((d > 24).mean())

    mean, share = off(_reference_frame(0.35))
    assert mean <= 0.35 and share <= 0.0025, (mean, share)
    mean, share = off(_reference_frame(0.30))
    assert mean > 0.35 and share > 0.0025, (mean, share)

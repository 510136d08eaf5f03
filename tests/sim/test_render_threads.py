"""Camera rigs made by several threads at once (`eval sim --batch N` episode threads)."""

import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent("""
    import threading
    from futureduet.sim.render import CameraRig
    import mujoco

    XML = ("<mujoco><worldbody><light pos='0 0 3'/><camera name='c' pos='0 -1 1' xyaxes='1 0 0 0 1 1'/>"
           "<geom type='box' size='.1 .1 .1'/></worldbody></mujoco>")
    keep, start = [], threading.Barrier(8)

    def lane():
        model = mujoco.MjModel.from_xml_string(XML)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        start.wait()  # every thread creates its GL context at the same moment
        rig = CameraRig(model, 32, 32)
        keep.append((rig, data, rig.rgb(data, "c").shape))

    threads = [threading.Thread(target=lane) for _ in range(8)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    print("rigs", len(keep), sorted({shape for _, _, shape in keep}))
""")  # the rigs stay open: the exit hook closes them


def test_rigs_made_by_threads_at_once_render_and_close_cleanly_at_exit():
    # Before GL contexts were created under one lock, 3 of 21 such runs printed an EGLError per
    # renderer at exit (mujoco's EGL display initialised by two threads, terminated before the
    # rigs were closed); several runs, since the race does not show in every one.
    for _ in range(4):
        p = subprocess.run([sys.executable, "-c", SCRIPT], check=False, capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr[-2000:]
        assert "rigs 8 [(32, 32, 3)]" in p.stdout
        assert "EGLError" not in p.stderr and "Exception ignored" not in p.stderr, p.stderr[-2000:]

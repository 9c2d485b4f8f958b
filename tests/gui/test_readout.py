"""Per-frame read-outs repaint without re-laying out their window (memorytalker_studio.readout.FrameReadout)."""

from __future__ import annotations

from PySide6.QtCore import QEvent, QObject

from memorytalker_studio.readout import FrameReadout


class _LayoutRequests(QObject):
    def __init__(self) -> None:
        super().__init__()
        self.count = 0

    def eventFilter(self, obj, ev) -> bool:  # noqa: N802
        if ev.type() == QEvent.Type.LayoutRequest:
            self.count += 1
        return False


def test_stepping_frames_does_not_lay_out_the_main_window(window, qtbot):
    """The transport's time and the style panel's lip opening change every frame; the main
    window (docks, panels) is not laid out again for it."""
    s = window.session
    s.seek(1)
    qtbot.wait(50)
    watch = _LayoutRequests()
    window.installEventFilter(watch)
    texts = set()
    for f in range(2, 12):
        s.seek(f)
        qtbot.wait(5)
        texts.add(window.transport.readout.text())
    window.removeEventFilter(watch)
    assert len(texts) == 10, "the read-out followed every frame"
    assert watch.count == 0


def test_readout_keeps_its_size_and_elides(qtbot):
    r = FrameReadout("0.000 / 0.00 s")
    qtbot.addWidget(r)
    hint = r.sizeHint()
    r.setText("a much longer text than the sample it was sized for " * 3)
    assert r.sizeHint() == hint
    assert r.text().startswith("a much longer")
    r.resize(hint)
    r.show()
    assert r.grab().width() == hint.width()

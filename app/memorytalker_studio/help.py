"""What every part of the studio shows, in words: one help text per panel, the "?" buttons
and dock title bars that show it, and the Help menu's panel guide.

Each text says what the quantity is in the model, its shape and how to read it. Widgets get
it as their What's This text (Shift+F1, then click a panel) and through a "?" button in
their title bar; Help > Panel Guide lists them all.
"""

from __future__ import annotations

from typing import Any

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QDialog,
    QDockWidget,
    QHBoxLayout,
    QLabel,
    QTextBrowser,
    QToolButton,
    QVBoxLayout,
    QWhatsThis,
    QWidget,
)

__all__ = ["PANEL_HELP", "help_html", "help_button", "install_help", "DockTitleBar",
           "PanelGuide"]

# key -> (title, text). Terms: T frames at 30 fps, n memory slots, c memory channels,
# V mesh vertices. Plain HTML (Qt's rich-text subset).
PANEL_HELP: dict[str, tuple[str, str]] = {
    "view": ("3D view", """
<p>The animated face: the decoder's per-vertex offsets added to the neutral template, shape
(<i>T</i> frames &times; <i>V</i> vertices &times; 3) in metres (4,706 vertices for the
bundled head), one mesh per frame at 30 fps.</p>
<p><b>Colour by displacement</b> (D): |v &minus; template| per vertex in mm, 0&ndash;5 mm.
<b>Colour by difference to predicted</b> (F): |v &minus; v<sub>predicted</sub>| in mm, the
distance between this mesh (with your style overrides) and the model's own prediction for
the clip: what your overrides change, even when it is a fraction of a millimetre.</p>
<p>Drag to rotate, wheel to zoom; keys 1&ndash;4 are camera presets.</p>"""),
    "transport": ("Transport", """
<p>Playback of the clip. The audio device's clock drives playback (no device: a silent timer,
said in the status bar). Frames are numbered from 0: "frame 40 / 165" is the 41st of 165
frames.</p><p>Space play/pause, Left/Right one frame, Shift+arrows 10, Home/End, L loop,
[ ] loop in/out, E every frame (no frame dropped, silent). Speed other than 1x is silent.
A/V offset: positive delays the face against the sound.</p>"""),
    "waveform": ("Waveform", """
<p>The clip's audio as the model hears it: shape (<i>N</i>,) samples, 16 kHz mono (the
file's own format is in the status bar). <b>Waveform</b>: the min/max envelope, amplitude in
full scale (&plusmn;1). <b>Mel spectrogram</b> (M): the style encoder's input, log-mel power,
shape (<i>F</i> frames at 100 per second &times; 80 mel bands), in dB (the colour bar).</p>
<p>The red line is the playhead: click or drag to seek. Yellow: the loop range.</p>
<p><b>Phone strip</b> (under the waveform, on the same time axis): the clip's phones with
their times, words above phones. They come from an alignment beside the clip
(CLIP.phones.json, CLIP.TextGrid, CLIP.lab) or opened with File &gt; Open Alignment, from a
transcript aligned by pocketsphinx (Tools &gt; Align Transcript), else from the content head
(the model's own phone per frame, arg-max of its logits; no words). The Lip sync panel says
which. <span style='color:#d9480f'><b>Orange</b></span>: bilabials (m b p), where the lips
must meet; <span style='color:#2b8a3e'><b>green</b></span>: open vowels (aa ae ao aw ay);
<span style='color:#d62728'><b>red outline</b></span>: a bilabial that did not close or an
open vowel that did not open. Click a phone to go to its tightest (or widest) frame.</p>
<p><b>Lip gap</b>: upper to lower lip on the midline of the predicted mesh, mm, one step per
frame (shape (<i>T</i>,) at 30 fps; about 1 mm with the lips sealed). A bilabial closes
when its tightest frame is &le; 2.5 mm (the dashed line); an open vowel opens when its widest
frame is &ge; 4 mm. Red &times;: the extreme frame of each failure. Hover for the gap at a
frame and the phone there. <span style='color:#d9480f'><b>Shaded</b></span>: frames the
bilabial closure step sealed (its weight, full height = 1; Style &gt; Bilabial Closure).</p>"""),
    "keys": ("Key addresses", """
<p><b>Key address</b> <i>K</i> = softmax(&kappa; &middot; content logits): which memory slot
each frame reads. Shape <i>T</i> frames &times; <i>n</i> slots; every frame's column sums to
1 (the colour bar). The logits come from the content head on the speech encoder, so with the
phone content head each slot stands for one phone (the row labels: even slots on the left,
odd slots on the right).</p>
<p><b>This frame</b>: the current frame's column as bars, one per slot. Hover for slot, frame,
time and value; click a cell to go to that frame and open that slot in the slot inspector.
The orange line marks the selected slot.</p>"""),
    "style": ("Style", """
<p><b>Style weights</b> w<sub>s</sub> = sigmoid(f<sub>s</sub>) &times; scale(f<sub>s</sub>):
one weight per memory slot, shape (<i>n</i>,), predicted by the style encoder from this clip's mel
spectrogram. The decoder reads memory row <i>k</i> multiplied by w<sub>s</sub>[k], so a
larger weight plays that slot's motion more strongly. Grey: predicted; blue: used (after
your overrides). Click a bar to select that slot and open it in the inspector.</p>
<p><b>Style scale</b>: the scalar scale(f<sub>s</sub>) in 0&ndash;5 (type any value in the
box; 1.00 is exact). Ticks under the slider mark the prediction and 1.0.
<b>Lip opening</b>: upper to lower lip on the midline at this frame, in mm, with your
overrides and as predicted: the mouth change you would otherwise have to spot by eye.
<b>Slot</b>: override one slot's weight. <b>Generic memory</b> (G): the stage-1 memory with
every weight 1. <b>Difference on face</b>: colour the face by its distance to the prediction.
<b>Bilabial closure</b> (C): after the decoder, seal the lips to 1.2 mm where the content head
hears /m b p/ (off: the decoder's output as it is; only for phone-head models on the bundled face).
A change re-decodes only the decoder, in the background; playback goes on.</p>"""),
    "retrieved": ("Retrieved memory", """
<p>What the decoder gets from the motion memory each frame:
retrieved = <i>K</i> &middot; diag(w<sub>s</sub>) &middot; <i>M</i>, shape <i>T</i> frames
&times; <i>c</i> channels (the memory <i>M</i> is <i>n</i> slots &times; <i>c</i> channels).</p>
<p>Top: the retrieved features. Middle: stylised minus generic retrieval
(<i>K</i>&middot;<i>M</i> with every weight 1): what the style weights change. Bottom: this
frame's vectors, blue stylised, grey generic. Values are model feature units (no physical
unit); the colour bars give the range.</p>"""),
    "arkit": ("ARKit curves", """
<p>The clip as the 52 ARKit blendshape weights a game engine or Live Link Face reads: each
frame's mesh solved for the weights (shape <i>T</i> frames &times; 52, each 0&ndash;1) on the
bundled head's ARKit basis (off the GUI thread). Drawn: the curves that move most over the
clip, named, against the frame, with the playhead; the title gives the fit error over the lip
vertices. A mesh without the ARKit basis has no curves.</p>"""),
    "lipsync": ("Lip sync", """
<p>The lip-sync check of the clip: for every bilabial (m b p) the tightest frame inside the
phone, for every open vowel (aa ae ao aw ay) the widest, from the predicted lip gap (shape
(<i>T</i>,), mm at 30 fps: the curve under the waveform). A bilabial <b>did not close</b> when its tightest frame stays
above 2.5 mm; an open vowel <b>did not open</b> when its widest frame stays under 4 mm.</p>
<p>First line: where the phones come from (an alignment file, a transcript aligned by
pocketsphinx, or the content head's own phone per frame) and the buttons to change it.
Then the four figures: bilabials closed (%), the median and worst tightest gap, the open
vowels' mean widest gap (target &ge; 8 mm), the leading silence's widest gap (&le; 2.5 mm),
and the correlation of the lip gap with the speech envelope. The table lists the failures
(<i>show all</i>: every bilabial and open vowel) with time, frame, word, phone, gap and
target: click a row to go to that frame. It is checked again after every decode, so a style
override's effect on closure shows at once. <tt>memorytalker lipsync AUDIO</tt> prints the same
report.</p>"""),
    "log": ("Log", """<p>Messages of the studio and the model (warnings also appear in the
status bar). Run with -v for more detail in the terminal.</p>"""),
    "inspector": ("Slot inspector", """
<p>What memory slot <i>k</i> means. <b>Activation</b>: its key address <i>K</i>[:, k], shape
(<i>T</i>,), over the frames (0&ndash;1), shaded where <i>k</i> is the top slot; click to seek.
<b>Style weight</b>: w<sub>s</sub>[k] predicted (grey) and used (blue) for every loaded clip
(the comparison panes join in). <b>Phones</b>: the phones under its top frames, from the
clip's phone timings (a synthetic-corpus clip, or a CLIP.phones.json sidecar of
[phone, start_s, end_s] rows).</p>
<p><b>What this slot moves</b>: the mesh the decoder makes when every frame reads slot
<i>k</i> alone (key address one-hot on <i>k</i>), coloured by displacement from the neutral
face in mm (per slot, or one fixed scale for every slot to compare them). Arrows show which
way the vertices move (lengthened to be visible); the grey outline is the neutral face.
The regions it moves most are named below, with its effect on the <b>lip gap</b> (mm on the
midline, + opens, &minus; closes: that mesh's gap minus the neutral face's, and the part its
memory row adds, i.e. the same decode with w<sub>s</sub>[k] = 0 as baseline) and, in this clip,
the lip gap at its top frames with its weight as used and set to 0.</p>
<p><b>All slots</b> (the tab beside the phones): every slot's lip-gap effect and the region it
moves most, ranked by "closes the lips most" and the other orders, or by how far a chosen face
region moves; click a row to inspect that slot.</p>
<p>Its slot selector and the Style panel's are one selection.</p>"""),
    "compare": ("Compare", """
<p>2&ndash;4 panes on a clock of their own: another clip, the same clip with another style,
another checkpoint (of any mesh: a release .pth trained on VOCASET's FLAME head plays beside
the default face), generic vs stylised, or a dataset sequence's prediction and ground truth.
Each pane draws its own mesh, framed by the camera preset; orbiting one turns the others to
the same view direction. Each header gives its frame and time ("ended at 3.00 s" once the
comparison runs past its end: it holds its last frame), its vertex count, the lip gap in mm
where the mesh's lip vertices are known, and its predicted and used style scale.</p>
<p>Transport: Space play/pause (the sound of the pane chosen under "sound"), &larr;/&rarr; step
(Shift: 10 frames), Home/End, L loop; the slider and the lanes below it span the longest pane
(a pale lane: that pane has ended); click the lanes to seek. The remove button takes any pane
away, the main one too (Add pane &gt; The main window's clip brings it back).</p>
<p>Below: the key addresses of the selected pane; the style weights of every pane (one colour
per pane, slots named by their phones; a model with other slots gets groups of its own) or
their difference to the first pane; and, with a ground-truth pane, the error over time of
every pane on its clip: the largest lip-vertex distance per frame in mm on its mesh (LVE
averages its square), or the lip-gap difference for a pane on another mesh. Per-vertex error
colours only on the ground truth's own mesh. Click the curve to seek.</p>
<p>Export comparison renders what the window shows: the panes side by side, each on its mesh,
"ended" where it has ended, optionally with a labelled internals strip, with the sound you
choose; it shows the memorytalker export command (one --pane per pane) that writes the same
frames, and its run.json records every pane's audio, checkpoint (with their sha256), template
and overrides.</p>"""),
    "speaker_map": ("Speaker map", """
<p>Do per-utterance style features cluster by speaker? Each point is one clip: its style
features f<sub>s</sub> (<i>n</i>,) (left) and its mean retrieved memory (<i>c</i>,) (right),
projected to 2-D by PCA, coloured by speaker. The silhouette score says how well the
speakers separate (1 tight separate clusters, 0 no structure).</p>"""),
    "export": ("Export", """
<p>Writes the clip as the studio shows it (current overrides and template): mp4 with sound,
PNG frames, FaceFormer .npy vertices (T, 3V), per-frame OBJ or PLY meshes, the internals .npz
and a run.json sidecar (checkpoint and audio hashes, overrides, fps, version) so any figure
can be re-made. The command shown below writes the same files from a terminal.</p>"""),
}


def help_html(key: str) -> str:
    """The help of panel ``key`` as rich text with its title."""
    title, text = PANEL_HELP[key]
    return f"<h3>{title}</h3>{text.strip()}"


def install_help(widget: QWidget, key: str) -> None:
    """Give ``widget`` the panel's What's This text (Shift+F1 mode)."""
    widget.setWhatsThis(help_html(key))


def help_button(key: str, parent: QWidget) -> QToolButton:
    """A small "?" button that shows the help of panel ``key`` beside itself."""
    btn = QToolButton(parent)
    btn.setText("?")
    btn.setObjectName(f"help.{key}")
    btn.setToolTip(f"What is this? ({PANEL_HELP[key][0]})")
    btn.setFocusPolicy(Qt.FocusPolicy.TabFocus)          # Tab, not a click, gives it focus
    btn.setAccessibleName(f"what is this? ({PANEL_HELP[key][0]})")
    btn.setAutoRaise(True)
    btn.clicked.connect(lambda: QWhatsThis.showText(
        btn.mapToGlobal(btn.rect().bottomLeft()), help_html(key), btn))
    return btn


class DockTitleBar(QWidget):
    """A dock's title bar: its title, a read-out line (hover values), "?", float and close.

    Mouse presses it does not use reach the dock, so dragging and double-click floating work
    as with the native title bar."""

    def __init__(self, dock: QDockWidget, key: str) -> None:
        super().__init__(dock)
        self.dock = dock
        row = QHBoxLayout(self)
        row.setContentsMargins(6, 1, 2, 1)
        row.setSpacing(4)
        self.title = QLabel(f"<b>{dock.windowTitle()}</b>", self)
        row.addWidget(self.title)
        self.readout = QLabel("", self)
        self.readout.setStyleSheet("color: #444;")
        self.readout.setTextFormat(Qt.TextFormat.PlainText)
        row.addWidget(self.readout, 1)
        self.help = help_button(key, self)
        row.addWidget(self.help)
        for text, tip, fn in (("\u29c9", "float / dock", lambda: dock.setFloating(not dock.isFloating())),
                              ("\u2715", "close (View > Panels opens it again)", dock.close)):
            b = QToolButton(self)
            b.setText(text)
            b.setToolTip(tip)
            b.setAutoRaise(True)
            b.setFocusPolicy(Qt.FocusPolicy.TabFocus)
            b.setAccessibleName(f"{tip.split(' (')[0]}: {dock.windowTitle()}")
            b.clicked.connect(fn)
            row.addWidget(b)

    def set_readout(self, text: str) -> None:
        self.readout.setText(text)


class PanelGuide(QDialog):
    """Help > Panel Guide: every panel's help text on one page."""

    def __init__(self, parent: Any = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("MemoryTalker Studio - panel guide")
        lay = QVBoxLayout(self)
        self.text = QTextBrowser(self)
        self.text.setHtml("<p>What each part of the studio shows. Shapes: <i>T</i> frames at "
                          "30 fps, <i>n</i> memory slots, <i>c</i> memory channels, <i>V</i> "
                          "vertices. Shift+F1 then a click on a panel shows its text alone.</p>"
                          + "".join(help_html(k) for k in PANEL_HELP))
        lay.addWidget(self.text)
        self.resize(640, 720)

"""The dockable panels of the studio's main window, one module per panel family.

* :mod:`.base`: :class:`~.base.Panel`, the base that follows a session (subscriptions, frame
  events skipped while hidden, the hover read-out signal);
* :mod:`.transport`: :class:`~.transport.TransportBar` (buttons, scrub slider, time read-out,
  speed, A/V offset);
* :mod:`.waveform`: :class:`~.waveform.WaveformPanel` (waveform or log-mel spectrogram over the
  overview strip);
* :mod:`.heatmaps`: the (rows x frames) heatmap panels, :class:`~.heatmaps.KeyAddressPanel` and
  :class:`~.heatmaps.RetrievedPanel`;
* :mod:`.style`: :class:`~.style.StylePanel` (style weights, scale, overrides, lip opening);
* :mod:`.log`: :class:`~.log.LogPanel`.

Each panel observes the :class:`memorytalker.studio.session.Session` and calls its command
methods. Static content (heatmaps, the waveform, style bars) is set once per result; per frame
a panel only moves playhead lines (:class:`memorytalker_studio.time_axis.Playhead`, one C++ call) and rewrites
one small path, so playback stays cheap (no BarGraphItem is rebuilt per frame: bars are one
``QGraphicsPathItem`` path, :class:`memorytalker_studio.plotkit.Bars`); a panel that is not visible (a tab
behind another) skips the per-frame work and catches up when shown. The time panels
(waveform, key addresses, retrieved) show a window of the clip that a
:class:`memorytalker_studio.time_axis.TimeNavigator` keeps on the playhead; the mouse wheel zooms them, a drag
pans them; heatmaps turn only the visible frames into an image.

Every plot names its axes, titles say in words what it shows (the formula second), heatmaps
have colour bars with their units, and hovering a plot emits a read-out line (slot name,
frame, time, value) through the panel's ``readout`` signal (the main window shows it in the
dock's title bar; a panel elsewhere shows it in its own line with ``own_readout=True``).
Each panel has a help text (:mod:`memorytalker_studio.help`). Plots keep a readable minimum height
(:data:`memorytalker_studio.plotkit.MIN_PLOT_HEIGHT`). The plotting helpers they share live in
:mod:`memorytalker_studio.plotkit`.
"""

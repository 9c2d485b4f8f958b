"""Exceptions whose message is shown to the user as it is (CLI stderr, GUI dialog).

Every error raised for bad input derives from :class:`MemoryTalkerError`, so the CLI and the
GUI catch one type and show ``str(err)``; anything else is a bug.
"""


class MemoryTalkerError(Exception):
    """Base class: a problem with the user's input or environment, with a clear message."""


class AudioError(MemoryTalkerError):
    """Audio that cannot be read or used (not audio, empty, NaN, too long...)."""


class CheckpointError(MemoryTalkerError):
    """A checkpoint that cannot be read or does not fit (shapes, version, backbone)."""


class TemplateError(MemoryTalkerError):
    """A neutral template that cannot be read or does not fit the model's vertex count."""


class BackboneError(MemoryTalkerError):
    """A content backbone that cannot be loaded (missing package, wrong file, bad hash)."""


class DatasetError(MemoryTalkerError):
    """A dataset on disk that is incomplete or inconsistent."""


class ExportError(MemoryTalkerError):
    """An output that cannot be written (unwritable path, full disk, cancelled): exports,
    ``infer``'s npz, ``eval --json``, a training run's folder."""


class SlotError(MemoryTalkerError, ValueError):
    """A memory slot index that the model does not have, or inputs that do not fit each other."""


class OverrideError(MemoryTalkerError, ValueError):
    """A style override that is not a finite number in range (style scale, slot weight)."""


class InferenceError(MemoryTalkerError):
    """The model produced unusable output (NaN or infinite vertices) for these inputs."""


class AudioInputError(MemoryTalkerError):
    """No usable live audio input (no PortAudio, no input device, a device that failed)."""


class WorkerError(MemoryTalkerError):
    """A worker process died (a signal, the OOM killer) before it finished its item."""


class SpeakerMapError(MemoryTalkerError, ValueError):
    """Inputs of the speaker map that do not fit (no clips, mismatched labels...), and points
    and labels that do not match in :func:`memorytalker.evaluation.metrics.silhouette`."""

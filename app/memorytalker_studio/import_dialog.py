"""The dialog that opens a checkpoint of the authors' release code (``.pth``) in the studio.

A release ``.pth`` is a bare state dict: no template, no dataset mode. The dialog asks for
both (the dataset pre-filled from the file's ``PPE.pe`` when it can tell), plus the optional
stage and HuBERT config of ``memorytalker import-release``; the session then converts the file
in a worker (:meth:`memorytalker.studio.session.Session.import_release`) and opens it.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtWidgets import QComboBox, QDialog, QDialogButtonBox, QFileDialog, QFormLayout, QLabel, QLineEdit, QWidget

from memorytalker.errors import MemoryTalkerError
from memorytalker.media.face import read_templates
from memorytalker.model.release_import import RELEASE_DATASETS, guess_dataset
from memorytalker_studio.file_types import TEMPLATE_FILTER, path_row


class ImportReleaseDialog(QDialog):
    """Asks for the dataset, template (``T.npy``, ``templates.pkl`` + subject, ``.obj``/``.ply``),
    stage and HuBERT config of a release checkpoint. :meth:`values` gives the keyword
    arguments of ``Session.import_release``."""

    def __init__(self, path: str | Path, parent: QWidget | None = None, *, template: str | Path | None = None,
                 start_dir: str = "") -> None:
        super().__init__(parent)
        self.path = Path(path)
        self.start_dir = start_dir or str(self.path.parent)
        self.setWindowTitle(f"Open release checkpoint - {self.path.name}")
        form = QFormLayout(self)
        form.addRow(QLabel(f"<b>{self.path.name}</b>: a checkpoint of the authors' release code. "
                           "It holds only weights: name the dataset it was trained on and the "
                           "subject's neutral face.", self))
        self.dataset = QComboBox(self)
        self.dataset.addItems(list(RELEASE_DATASETS))
        guess = guess_dataset(self.path)
        if guess:
            self.dataset.setCurrentText(guess)
        form.addRow("dataset" + (" (from its PPE table)" if guess else ""), self.dataset)
        self.template = QLineEdit(str(template) if template else "", self)
        self.template.setPlaceholderText("T.npy, templates.pkl, or a mesh .obj/.ply")
        self.template.textChanged.connect(self._template_changed)
        form.addRow("template", path_row(self.template, self._browse))
        self.subject = QComboBox(self)
        self.subject.setEnabled(False)
        form.addRow("subject (templates.pkl)", self.subject)
        self.stage = QComboBox(self)
        self.stage.addItems(["auto", "1", "2"])
        form.addRow("stage", self.stage)
        self.hubert = QLineEdit(self)
        self.hubert.setPlaceholderText("optional: the HuBERT config.json (default: from the shapes)")
        form.addRow("HuBERT config", path_row(self.hubert, self._browse_hubert))
        self.buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Open
                                        | QDialogButtonBox.StandardButton.Cancel, parent=self)
        self.buttons.accepted.connect(self.accept)
        self.buttons.rejected.connect(self.reject)
        form.addRow(self.buttons)
        self._template_changed(self.template.text())

    def _browse(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Template", self.start_dir, TEMPLATE_FILTER)
        if path:
            self.template.setText(path)

    def _browse_hubert(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "HuBERT config", self.start_dir, "JSON (*.json)")
        if path:
            self.hubert.setText(path)

    def _template_changed(self, text: str) -> None:
        """A templates.pkl lists its subjects in the subject box."""
        self.subject.clear()
        p = Path(text.rsplit(":", 1)[0] if ".pkl:" in text else text)
        is_pkl = p.suffix.lower() == ".pkl" and p.is_file()
        if is_pkl:
            try:
                self.subject.addItems(sorted(read_templates(p)))
            except MemoryTalkerError as err:
                self.subject.addItem(f"(unreadable: {err})")
            if ".pkl:" in text:
                self.subject.setCurrentText(text.rsplit(":", 1)[1])
        self.subject.setEnabled(is_pkl)
        self.buttons.button(QDialogButtonBox.StandardButton.Open).setEnabled(bool(text.strip()))

    def template_spec(self) -> str:
        text = self.template.text().strip()
        base = text.rsplit(":", 1)[0] if ".pkl:" in text else text
        if Path(base).suffix.lower() == ".pkl" and self.subject.isEnabled() and self.subject.currentText():
            return f"{base}:{self.subject.currentText()}"
        return text

    def values(self) -> dict:
        """Keyword arguments of ``Session.import_release`` (besides the path)."""
        return {"dataset": self.dataset.currentText(), "template": self.template_spec(),
                "stage": self.stage.currentText(), "hubert_config": self.hubert.text().strip() or None}

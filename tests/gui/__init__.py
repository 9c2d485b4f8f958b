"""The studio's tests (pytest-qt under Xvfb): a package, so that they import ``tests.gui.helpers``."""

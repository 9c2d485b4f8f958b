"""The test suite: a package, so that its modules import ``tests.helpers`` (and ``tests.gui.helpers``)."""

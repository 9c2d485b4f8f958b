"""Small shared helpers: events (Observable), progress/cancel, files."""

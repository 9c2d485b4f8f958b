# The linters CI runs (.ci/run), on every commit: `.venv/bin/pre-commit install` once.
# Local hooks with the project's own pinned tools (the dev extra), so the versions match CI.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types: [python]
      - id: mypy
        name: mypy (memorytalker, app)
        entry: .venv/bin/mypy
        language: system
        types: [python]
        pass_filenames: false
      - id: lint-imports
        name: import contracts (lint-imports)
        entry: .venv/bin/lint-imports
        language: system
        types: [python]
        pass_filenames: false

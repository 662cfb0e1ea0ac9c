# The checks .ci/run makes, before each commit: `.venv/bin/pre-commit install` once (pre-commit is in the dev
# extra; ./scripts/test makes .venv). Each hook runs over the whole tree, as CI does, so a hook passes exactly when
# CI's check would.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check .
        language: system
        pass_filenames: false
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check .
        language: system
        pass_filenames: false
        types: [python]
      - id: mypy
        name: mypy (scripts/typecheck)
        entry: scripts/typecheck
        language: system
        pass_filenames: false
        types_or: [python, toml]

# Run `pre-commit install` once; the hooks then run on every commit. They use the ruff and
# mypy of the project's environment (pip install -e ".[all,test]"), so the versions and
# the settings (pyproject.toml) are the ones .ci/run uses.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --fix --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format
        entry: ruff format --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy
        entry: .ci/typecheck
        language: system
        types: [python]
        pass_filenames: false

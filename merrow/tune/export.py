"""Write a new vehicle file with a trial's values and where they came from (``merrow tune --export``).

The new file is the original's data with each tuned setting replaced (a whole vector
where one element was tuned, so the file stays readable) and a ``provenance:`` block;
it is validated before it is written, and it never replaces an existing file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from merrow.config.errors import ConfigError
from merrow.config.overrides import config_data
from merrow.tune.setup import Tuning, vehicle_value
from merrow.tune.summary import TuningSummary

__all__ = ["export_vehicle"]


def _setting(key: str) -> list[str]:
    """The path of the setting a key is part of (``mpc.position_weight.0`` -> ``[mpc, position_weight]``)."""
    parts = key.split(".")
    while parts and parts[-1].isdigit():
        parts.pop()
    return parts


def _provenance(tuning: Tuning, summary: TuningSummary) -> dict[str, Any]:
    def named(values: Any) -> dict[str, float | None] | None:
        if values is None:
            return None
        return dict(zip(summary.objective_labels, values, strict=True))

    return {
        "study": summary.name,
        "storage": summary.storage,
        "trial": summary.trial,
        "tuning_file": str(tuning.path),
        "tuned_from": str(tuning.vehicle_path),
        "parameters": dict(summary.params),
        "training": {"default": named(summary.training_default), "tuned": named(summary.training_tuned)},
        "heldout": {
            "default": named(summary.heldout.default.objectives),
            "tuned": named(summary.heldout.tuned.objectives),
            "failing_cases_default": summary.heldout.default.failing,
            "failing_cases_tuned": summary.heldout.tuned.failing,
        },
        "seeds": {
            "search": summary.seed,
            "training": sorted({spec.seed for spec in tuning.training.cases}),
            "heldout": sorted({spec.seed for spec in tuning.heldout.cases}),
        },
        "merrow_version": summary.version,
    }


def export_vehicle(tuning: Tuning, summary: TuningSummary, path: Path) -> Path:
    """Write the vehicle file of the summary's chosen trial to ``path``.

    Raises:
        ConfigError: ``path`` exists (the tuned vehicle file among them), or the new file does not validate.
    """
    from merrow.config.loader import load_config, read_yaml

    path = Path(path)
    if path.exists():
        raise ConfigError([f"--export {path}: the file exists; the tuned vehicle is written to a new file only"])
    tuned = load_config(tuning.vehicle_path, "vehicle", tuning.vehicle_overrides(summary.params))
    resolved = config_data(tuned)
    data = read_yaml(tuning.vehicle_path)
    for parameter in tuning.config.parameters:
        for key in parameter.all_keys:
            setting = _setting(key)
            node = data
            for part in setting[:-1]:
                node = node.setdefault(part, {})
            node[setting[-1]] = vehicle_value(resolved, ".".join(setting))
    data["provenance"] = _provenance(tuning, summary)
    text = (
        f"# {tuning.vehicle.name}, tuned by `merrow tune {tuning.path.name}` (study {summary.name!r}, trial "
        f"{summary.trial}) from {tuning.vehicle_path}.\n"
        "# The tuned settings replace the original's; `provenance` says where they came from.\n"
        + yaml.safe_dump(data, sort_keys=False, allow_unicode=True, default_flow_style=None)  # vectors on a line
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".part")
    temporary.write_text(text)
    try:
        load_config(temporary, "vehicle")
    except ConfigError as exc:
        temporary.unlink()
        raise ConfigError(
            [f"--export {path}: the tuned vehicle file does not validate: {line}" for line in exc.problems]
        ) from None
    temporary.rename(path)
    return path

"""A tuning file loaded with everything it names: the vehicle, both suites, and the values a trial sets.

:func:`load_tuning` gives a :class:`Tuning`; the launch-config loader calls
:func:`tuning_problems` for ``kind: tuning`` files, so ``merrow validate`` reports the
same errors: a parameter key the vehicle file does not have, a range end the setting does
not accept, a suite that does not load, a case that flies another vehicle.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from merrow.check.case import CaseSpec
from merrow.check.suite import Suite, load_suite
from merrow.config.errors import ConfigError
from merrow.config.overrides import apply_overrides, config_data
from merrow.config.tuning import ParameterConfig, TuningConfig
from merrow.config.vehicle import VehicleConfig

__all__ = ["Tuning", "load_tuning", "number_text", "tuning_problems", "vehicle_value"]


def number_text(value: float) -> str:
    """A number as YAML reads it back as a number (PyYAML reads ``1e-05`` as text; ``1.0e-05`` is a float)."""
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    text = repr(float(value))
    mantissa, sep, exponent = text.partition("e")
    if sep and "." not in mantissa:
        text = f"{mantissa}.0e{exponent}"
    return text


def vehicle_value(data: Mapping[str, Any], key: str) -> Any:
    """The value at a dotted key (list elements by index) of a vehicle's data; KeyError if there is none."""
    node: Any = data
    for part in key.split("."):
        if isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            raise KeyError(key)
    return node


def _overrides(parameters: Sequence[ParameterConfig], values: Mapping[str, float], prefix: str) -> tuple[str, ...]:
    return tuple(
        f"{prefix}{key}={number_text(values[parameter.label])}"
        for parameter in parameters
        if parameter.label in values
        for key in parameter.all_keys
    )


@dataclass(frozen=True)
class Tuning:
    """A loaded tuning file.

    Attributes:
        config: The validated file.
        path: The file.
        vehicle_path: The vehicle file tuned.
        vehicle: The vehicle file, loaded.
        training: The training suite, expanded.
        heldout: The held-out suite, expanded.
        defaults: The vehicle file's own value of each parameter (of its first key), by name.
    """

    config: TuningConfig
    path: Path
    vehicle_path: Path
    vehicle: VehicleConfig
    training: Suite
    heldout: Suite
    defaults: dict[str, float]

    def vehicle_overrides(self, values: Mapping[str, float]) -> tuple[str, ...]:
        """``KEY=VALUE`` overrides of the vehicle file that set a trial's values."""
        return _overrides(self.config.parameters, values, "")

    def cases(self, suite: Suite, values: Mapping[str, float] | None) -> tuple[CaseSpec, ...]:
        """The suite's cases flying the vehicle with these values (applied last); None: the vehicle file's own."""
        if not values:
            return suite.cases
        extra = _overrides(self.config.parameters, values, "vehicle.")
        return tuple(dataclasses.replace(spec, overrides=(*spec.overrides, *extra)) for spec in suite.cases)

    def defaults_in_range(self) -> bool:
        """Whether the vehicle file's own values lie inside every searched range (so they can be a trial)."""
        return all(
            parameter.low <= self.defaults[parameter.label] <= parameter.high
            and all(self._value(key) == self.defaults[parameter.label] for key in parameter.all_keys)
            for parameter in self.config.parameters
        )

    def _value(self, key: str) -> float:
        return float(vehicle_value(config_data(self.vehicle), key))

    def digest(self) -> str:
        """A hash of what the trials are scored on: the file's search and objectives and every expanded case.

        A study is resumed only from a file of the same digest.
        """
        config = config_data(self.config)
        config.pop("description", None)
        config["search"].pop("trials", None)  # more trials may be asked for on resuming
        data = {
            "config": config,
            "vehicle": config_data(self.vehicle),
            "training": [spec.digest() for spec in self.training.cases],
        }
        return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _detail(exc: ConfigError) -> str:
    """A vehicle error without the file-and-override prefix (``mpc.horizon: expected ...``)."""
    lines = []
    for line in exc.problems:
        head, sep, rest = line.partition(": ")
        lines.append(rest if sep and " with --set " in head else line)
    return "; ".join(lines)


def _parameter_problems(config: TuningConfig, vehicle_path: Path, vehicle: VehicleConfig, where: str) -> list[str]:
    from merrow.config.loader import load_config

    data = config_data(vehicle)
    problems: list[str] = []
    for index, parameter in enumerate(config.parameters):
        at = f"{where}: parameters[{index}] ({parameter.label})"
        missing = []
        not_numbers = []
        for key in parameter.all_keys:
            try:
                value = vehicle_value(data, key)
            except KeyError:
                missing.append(key)
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                not_numbers.append(
                    f"{at}: {key} is not a number in {vehicle_path} (it is {value!r}), so it cannot be tuned"
                )
        if not_numbers:
            problems.extend(not_numbers)
            continue
        if missing:
            try:
                apply_overrides(data, "vehicle", [f"{key}=0" for key in missing])
                why = ""
            except ConfigError as exc:  # names the first missing part and the keys known there
                why = " (" + "; ".join(line.split(": ", 1)[-1] for line in exc.problems) + ")"
            problems.append(f"{at}: {vehicle_path} has no key {', '.join(missing)}{why}")
            continue
        for end in ("low", "high"):
            value = getattr(parameter, end)
            text = number_text(int(value) if parameter.integer else value)
            try:
                load_config(vehicle_path, "vehicle", [f"{key}={text}" for key in parameter.all_keys])
            except ConfigError as exc:
                problems.append(f"{at}: {end}={text} is outside what the vehicle file accepts: {_detail(exc)}")
    return problems


def _suite_problems(suite: Suite, label: str, vehicle: VehicleConfig, where: str) -> list[str]:
    from merrow.check.flights import load_case_scenario

    problems: list[str] = []
    names: dict[tuple[str, tuple[str, ...]], str] = {}
    for spec in suite.cases:
        key = (spec.scenario, spec.overrides)
        if key not in names:
            try:
                names[key] = load_case_scenario(spec).vehicle.name
            except ConfigError as exc:
                problems.extend(exc.problems)
                continue
        if names[key] != vehicle.name:
            problems.append(
                f"{where}: {label}: case {spec.name} flies the vehicle {names[key]!r}, "
                f"the tuning is of {vehicle.name!r}"
            )
    return problems


def tuning_problems(config: TuningConfig, path: Path) -> list[str]:
    """Every problem of a validated tuning file with the files it names (one line each; empty: none)."""
    try:
        load_tuning(path, config)
    except ConfigError as exc:
        return list(exc.problems)
    return []


def load_tuning(path: Path, config: TuningConfig | None = None) -> Tuning:
    """Load a tuning file, its vehicle and both suites, and check that they fit together.

    Args:
        path: The tuning file.
        config: The file already validated (by the loader); None: load it.

    Raises:
        ConfigError: one line per problem.
    """
    from merrow.config.loader import load_config, resolve_path

    path = Path(path)
    if config is None:
        loaded = load_config(path, "tuning")
        assert isinstance(loaded, TuningConfig)
        config = loaded
    problems: list[str] = []
    folder = path.parent

    def resolved(value: str, key: str) -> Path | None:
        try:
            return resolve_path(value, folder)
        except ValueError as exc:
            problems.append(f"{path}: {key}: {exc}")
            return None

    vehicle_path = resolved(config.vehicle, "vehicle")
    vehicle: VehicleConfig | None = None
    if vehicle_path is not None:
        try:
            loaded = load_config(vehicle_path, "vehicle")
        except ConfigError as exc:
            problems.extend(f"{path}: vehicle: {line}" for line in exc.problems)
        else:
            assert isinstance(loaded, VehicleConfig)
            vehicle = loaded
    suites: dict[str, Suite] = {}
    for key in ("training", "heldout"):
        suite_path = resolved(getattr(config, key), key)
        if suite_path is None:
            continue
        try:
            suites[key] = load_suite(suite_path)
        except ConfigError as exc:
            problems.extend(f"{path}: {key}: {line}" for line in exc.problems)
    if vehicle is not None and vehicle_path is not None:
        problems.extend(_parameter_problems(config, vehicle_path, vehicle, str(path)))
        for key, suite in suites.items():
            problems.extend(_suite_problems(suite, key, vehicle, str(path)))
    if problems:
        raise ConfigError(problems)
    assert vehicle is not None and vehicle_path is not None
    data = config_data(vehicle)
    defaults = {parameter.label: float(vehicle_value(data, parameter.all_keys[0])) for parameter in config.parameters}
    return Tuning(config, path, vehicle_path, vehicle, suites["training"], suites["heldout"], defaults)

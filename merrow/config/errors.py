"""The error every launch-config problem is reported as."""

from __future__ import annotations


class ConfigError(Exception):
    """One or more problems in launch configuration files.

    Attributes:
        problems: One line per problem, each naming file, key and expectation.
    """

    def __init__(self, problems: list[str]) -> None:
        super().__init__("\n".join(problems))
        self.problems = problems

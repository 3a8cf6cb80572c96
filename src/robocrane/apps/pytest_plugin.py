"""A pytest plugin: every ``*.scenario.toml`` file is a test item.

Registered as the ``pytest11`` entry point ``robocrane-scenarios``, so once
robocrane is installed a directory of scenario files is a test suite::

    pytest examples/scenarios            # or your own directory
    pytest --update-golden my/scenarios  # rewrite the golden traces (and say so)

Each item runs the scenario on the simulated crane
(:func:`robocrane.apps.scenario.run_scenario`) and fails with one line per unmet
expectation. A malformed file fails with the one-line error that names the file
and the field. A scenario with ``xfail = "reason"`` is an expected failure: it is
reported XFAIL while it fails, XPASS once it passes (not strict: turn the drill on
by deleting the field). Items carry the ``slow`` mark.

The plugin imports nothing heavy until a scenario file is collected.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

SUFFIX = ".scenario.toml"
_NOTES = pytest.StashKey[list[str]]()


class ScenarioFailed(Exception):
    """A scenario ran and some of its expectations were not met."""

    def __init__(self, failures: list[str]) -> None:
        self.failures = failures
        super().__init__("\n".join(failures))


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("robocrane", "robocrane scenario files")
    group.addoption("--update-golden", action="store_true", default=False,
                    help="rewrite the golden traces of *.scenario.toml files instead of "
                         "comparing with them")


def pytest_configure(config: pytest.Config) -> None:
    config.stash[_NOTES] = []


def pytest_collect_file(file_path: Path, parent: pytest.Collector) -> pytest.Collector | None:
    if file_path.name.endswith(SUFFIX):
        return ScenarioFile.from_parent(parent, path=file_path)
    return None


class ScenarioFile(pytest.File):
    """One scenario file (one item)."""

    def collect(self) -> Any:
        yield ScenarioItem.from_parent(self, name=self.path.name[: -len(SUFFIX)])


class ScenarioItem(pytest.Item):
    """A scenario run on the simulated crane."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        from robocrane.apps.scenario import ScenarioError, load_scenario

        self.scenario: Any = None
        self.load_error: ScenarioError | None = None
        try:
            self.scenario = load_scenario(self.path)
        except ScenarioError as exc:
            self.load_error = exc
        self.add_marker(pytest.mark.slow)
        if self.scenario is not None and self.scenario.xfail:
            self.add_marker(pytest.mark.xfail(reason=self.scenario.xfail, strict=False,
                                              raises=ScenarioFailed))

    def runtest(self) -> None:
        from robocrane.apps.scenario import run_scenario

        if self.load_error is not None:
            raise self.load_error
        update = bool(self.config.getoption("update_golden", False))
        _tr, summary, failed = run_scenario(self.scenario, update_golden=update)
        notes = list(summary.get("notes", []))
        if notes:
            self.config.stash[_NOTES].extend(notes)
            self.add_report_section("call", "notes", "\n".join(notes))
        if failed:
            raise ScenarioFailed(failed)

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException],
                     style: Any = None) -> Any:
        from robocrane.errors import RobocraneError

        if isinstance(excinfo.value, ScenarioFailed):
            return "\n".join(excinfo.value.failures)
        if isinstance(excinfo.value, RobocraneError):
            return str(excinfo.value)
        return super().repr_failure(excinfo)

    def reportinfo(self) -> tuple[Any, int, str]:
        return self.path, 0, f"scenario {self.name}"


def pytest_terminal_summary(terminalreporter: Any, config: pytest.Config) -> None:
    notes = config.stash.get(_NOTES, [])
    if notes:
        terminalreporter.section("robocrane scenarios")
        for n in notes:
            terminalreporter.write_line(n)

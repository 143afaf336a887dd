"""What a test needs from the machine, and what happens where it is missing.

``@pytest.mark.needs("netns")`` (or ``"split"``) names a capability. Where it is missing, the
test is skipped with the reason and what to install, and ``-rs`` prints it; under CI (``CI``
set) it fails instead, so a machine that lost a tool cannot pass by running fewer tests.
"""

from __future__ import annotations

import functools
import os
import pathlib

import pytest

# The suite's own nodes (the toy pipeline): registered here, and in every process the tests
# start (the launcher's children included), which import the modules $CABLETOW_EXTRA_NODES names.
_REPO = str(pathlib.Path(__file__).resolve().parents[1])
os.environ["CABLETOW_EXTRA_NODES"] = "tests.runtime.toy_nodes"
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, (_REPO, os.environ.get("PYTHONPATH"))))
import tests.runtime.toy_nodes  # noqa: E402,F401  (registers toy_source, toy_filter here)


@functools.cache
def _netns_error() -> str | None:
    from cabletow.runtime import netns
    if netns.available():
        return None
    return ("cannot create a private network namespace (`unshare -rn`): install util-linux and "
            "iproute2 (apt-get install -y util-linux iproute2) and allow unprivileged user namespaces")


@functools.cache
def _split_error() -> str | None:
    from cabletow.launcher import split
    error = split.requirements_error()
    return None if error is None else f"{error} (apt-get install -y iproute2; run as root)"


CAPABILITIES = {"netns": _netns_error, "split": _split_error}


def missing(what: str, why: str) -> None:
    """Skip (fail under CI) a test whose ``what`` is not on this machine."""
    text = f"needs {what}: {why}"
    if os.environ.get("CI"):
        pytest.fail(f"{text} (CI is set: a missing capability is a failure, not a skip)", pytrace=False)
    pytest.skip(text)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "needs(capability): netns or split; skipped where missing, failed under CI")


@pytest.hookimpl(tryfirst=True)  # before xdist's own hook reads the groups into the test ids
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under ``pytest -n 2 --dist loadgroup`` (``make test``): every test runs in order on one
    worker, except the long in-process closed loops marked ``parallel`` (memq://, ephemeral
    ports: nothing shared), which run module by module on the other. The multi-process runs
    keep one core's headroom, as on a 2-core robot computer."""
    for item in items:
        group = item.module.__name__ if item.get_closest_marker("parallel") else "serial"
        item.add_marker(pytest.mark.xdist_group(group))


def pytest_runtest_setup(item: pytest.Item) -> None:
    for mark in item.iter_markers("needs"):
        for capability in mark.args:
            error = CAPABILITIES[capability]()
            if error is not None:
                missing(capability, error)


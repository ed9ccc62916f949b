import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--update-refs", action="store_true",
                     help="regenerate regression references (only on a full run of tests/regression)")


@pytest.fixture
def update_refs(request: pytest.FixtureRequest) -> bool:
    flag = bool(request.config.getoption("--update-refs"))
    if flag and request.config.args and any("::" in a for a in request.config.args):
        pytest.fail("--update-refs regenerates references only on a full run, not a single test")
    return flag


def pytest_terminal_summary(terminalreporter) -> None:  # type: ignore[no-untyped-def]
    """After --update-refs: what moved in each reference, so the reviewer sees it beside the git diff."""
    from tests.regression.compare import UPDATES

    if UPDATES:
        terminalreporter.section("regression references updated")
        for line in UPDATES:
            terminalreporter.write_line(line)

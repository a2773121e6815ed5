"""Records every skipped test and its reason in $TANDEM_SKIP_FILE (when
set), so `make test` can repeat the skips as its last lines: a skip must
not read as a pass."""
import os


def _record(nodeid, longrepr):
    path = os.environ.get("TANDEM_SKIP_FILE")
    if not path:
        return
    # A skip's longrepr is (file, line, "Skipped: reason").
    reason = longrepr[-1] if isinstance(longrepr, tuple) else str(longrepr)
    reason = reason.removeprefix("Skipped: ").replace("\n", " ")
    with open(path, "a", encoding="utf-8") as f:
        f.write(f"SKIPPED python {nodeid}: {reason}\n")


def pytest_collectreport(report):
    # Module-level skips (a missing optional package) happen at collection.
    if report.skipped:
        _record(report.nodeid, report.longrepr)


def pytest_runtest_logreport(report):
    if report.skipped:
        _record(report.nodeid, report.longrepr)

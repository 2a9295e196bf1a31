"""Suite-wide set-up: how `make test` spreads the tests over pytest-xdist workers.

`make test` runs `pytest -n 3 --dist loadgroup`. Each test file is one group (its tests run
in order in one worker and share its module fixtures), so the real-time flights of one file
run one after the other while another worker flies another file's and a third runs the
CPU-bound lockstep tests: the flights use a fraction of a core each. Tests marked
`fixed_ports` bind the shipped missions' fixed ports (udp 14540, 51001, 14650 and the plant's
defaults) and share one group, so no two of them ever run at once.
"""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config, items):
    for item in items:
        group = "fixed_ports" if item.get_closest_marker("fixed_ports") else \
            item.nodeid.split("::", 1)[0]
        item.add_marker(pytest.mark.xdist_group(group))

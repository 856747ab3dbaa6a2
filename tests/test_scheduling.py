"""The suite's file order for xdist's ``loadfile``: costliest marked files first, files kept whole."""

import conftest
import pytest


class _Item:
    def __init__(self, path, seconds=None):
        self.path, self._marker = path, pytest.mark.cpu_seconds(seconds).mark if seconds else None

    def get_closest_marker(self, name):
        return self._marker if name == "cpu_seconds" else None


def test_costliest_marked_files_first_and_each_file_kept_together():
    items = [_Item("a", None), _Item("a", None), _Item("b", 50), _Item("c", None), _Item("d", 800), _Item("d", 800),
             _Item("e", 50)]
    conftest.pytest_collection_modifyitems(None, items)
    assert [i.path for i in items] == ["d", "d", "b", "e", "a", "a", "c"]


def test_xdist_keeps_the_order():
    class Option:
        loadscopereorder = True

    class Config:
        option = Option()
        lines = []

        def addinivalue_line(self, name, line):
            self.lines.append((name, line))

    config = Config()
    conftest.pytest_configure(config)
    assert config.option.loadscopereorder is False and config.lines[0][0] == "markers"

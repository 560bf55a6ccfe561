"""make test's passes pick their files by their markers' text (test/conftest.py)."""

import conftest


class Item:
    """A collected test as conftest's check reads it: its file, id and markers."""

    def __init__(self, path, markers):
        self.path, self.nodeid, self._markers = path, f'{path.name}::test', markers

    def get_closest_marker(self, name):
        return name if name in self._markers else None


def test_a_pass_marker_without_its_text_in_the_file_is_refused(tmp_path):
    hidden = tmp_path / 'test_hidden.py'
    hidden.write_text('from helpers import ROS_TEST\n')
    marked = tmp_path / 'test_marked.py'
    marked.write_text('@pytest.mark.ros\n@pytest.mark.serial\n')
    assert conftest._unfound_markers([Item(marked, {'ros', 'serial'}), Item(hidden, set()),
                                      Item(marked, {'slow'})]) == []
    assert conftest._unfound_markers([Item(hidden, {'ros'}), Item(marked, {'foreground'})]) == [
        'test_hidden.py::test: marked ros, but its file has no "mark.ros"',
        'test_marked.py::test: marked foreground, but its file has no "mark.foreground"']

"""The progress bar of batched evaluations moves per episode, once each (eval/sim_eval.py)."""

import json
import time

from futureduet.eval.sim_eval import EpisodeTicker, _report_one, episode_path


class Bar:
    def __init__(self):
        self.n = 0

    def update(self, k):
        self.n += k

    def write(self, m):
        pass

    def set_postfix(self, **k):
        pass


def _finish(out, task, seed):
    path = episode_path(out, task, seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    row = {"task": task, "seed": seed, "success": True, "length": 10, "seconds": 0.1}
    path.write_text(json.dumps(row))
    return row


def test_each_episode_moves_the_bar_once_whether_its_file_or_its_row_comes_first(tmp_path):
    jobs = [("push", 1000000, False), ("push", 1000001, False), ("drawer-close", 1000000, False)]
    bar = Bar()
    ticker = EpisodeTicker(tmp_path, jobs, bar, enabled=False)
    ticker.poll()
    assert bar.n == 0
    first = _finish(tmp_path, "push", 1000000)
    ticker.poll()
    ticker.poll()
    assert bar.n == 1  # the file, seen twice, counts once
    _report_one(first, bar, ticker)
    assert bar.n == 1  # its row arriving later does not count it again
    second = {"task": "push", "seed": 1000001, "success": False, "length": 0, "seconds": 0.0, "error": "boom"}
    _report_one(second, bar, ticker)  # a row with no file (an error row) counts when it arrives
    assert bar.n == 2
    _finish(tmp_path, "push", 1000001)
    ticker.poll()
    assert bar.n == 2
    _finish(tmp_path, "push", 1000005)  # not a pending episode of this run
    ticker.poll()
    assert bar.n == 2


def test_the_watching_thread_counts_files_as_they_appear(tmp_path):
    bar = Bar()
    with EpisodeTicker(tmp_path, [("push", 1000000, False)], bar, interval=0.01):
        _finish(tmp_path, "push", 1000000)
        deadline = time.monotonic() + 30
        while bar.n == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert bar.n == 1
    assert bar.n == 1

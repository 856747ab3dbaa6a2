"""``process_exit.exit_now``, how ``train.py`` and ``eval.py`` end: the exit code, the atexit
handlers and the flushed streams of a normal exit, without the interpreter's teardown, and a
normal exit while a non-daemon thread still works."""

import os
import subprocess
import sys

import pytest

MODULE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "jumpjax", "runs", "process_exit.py")

# loads the module by its path (not the jumpjax package, whose import takes seconds), then: an atexit
# handler, an unflushed line on stdout, an object that a teardown would finalise, and the exit
SCRIPT = f"""
import atexit, importlib.util, sys, threading, time
spec = importlib.util.spec_from_file_location("process_exit", {MODULE!r})
process_exit = importlib.util.module_from_spec(spec); spec.loader.exec_module(process_exit)
atexit.register(lambda: print("atexit ran", end=""))
class Finalised:
    def __del__(self):
        print("teardown ran", end="")
kept = Finalised()
sys.stdout.write("buffered; ")
if sys.argv[2] == "thread":  # a non-daemon thread that finishes after exit_now is called
    threading.Thread(target=lambda: (time.sleep(0.3), print("thread done; ", end=""))).start()
process_exit.exit_now(eval(sys.argv[1]))
"""


def _run(code: str, thread: str = "none"):
    return subprocess.run([sys.executable, "-c", SCRIPT, code, thread], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("code, rc", [("3", 3), ("0", 0), ("None", 0)])
def test_exit_now_keeps_the_code_the_atexit_handlers_and_the_buffered_output_but_skips_the_teardown(code, rc):
    done = _run(code)
    assert done.returncode == rc, done.stderr
    assert done.stdout == "buffered; atexit ran"  # a normal exit would add "teardown ran"


def test_exit_now_with_a_message_prints_it_and_exits_1_as_sys_exit_does():
    done = _run("'error: bad'")
    assert (done.returncode, done.stdout, done.stderr.strip()) == (1, "buffered; atexit ran", "error: bad")


def test_exit_now_exits_normally_while_a_non_daemon_thread_runs():
    done = _run("5", "thread")
    assert done.returncode == 5
    assert done.stdout.startswith("buffered; thread done; atexit ran"), done.stdout  # waited for the thread


def test_the_clis_end_through_exit_now():
    root = os.path.dirname(MODULE).rsplit(os.sep, 2)[0]
    for cli in ("train.py", "eval.py"):
        with open(os.path.join(root, cli)) as f:
            tail = f.read().rsplit('if __name__ == "__main__":', 1)[1]
        assert "exit_now(code)" in tail and "code = main()" in tail, cli

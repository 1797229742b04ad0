"""The command line as the tests drive it: one call, its exit code and what it printed."""

from volumelight import cli


def run(capsys, *argv):
    """``volumelight ARGV…`` in this process: (exit code, stdout, stderr)."""
    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def one_line_exit_2(code, err, *needles):
    """Bad input's promise: exit 2 and one line ``volumelight: …`` holding every needle."""
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("volumelight: "), err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, err

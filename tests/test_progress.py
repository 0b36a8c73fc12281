import io

from pia.progress import Progress


def test_progress_reports_count_and_eta():
    stream = io.StringIO()
    with Progress(10, "work", stream=stream, log_every_s=0.0) as bar:
        for _ in range(10):
            bar.update(1, loss=0.5)
    out = stream.getvalue().strip().splitlines()
    assert out[-1].startswith("work: [####################] 10/10 100%")
    assert "loss=0.5" in out[-1] and "eta" in out[-1]


def test_progress_resumes_from_initial():
    stream = io.StringIO()
    bar = Progress(4, "resume", initial=3, stream=stream, log_every_s=0.0)
    bar.update(1)
    assert "4/4" in stream.getvalue()

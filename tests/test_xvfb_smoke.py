import os


def test_display_is_available():
    """pytest-xvfb gives the suite an X server (VTK views need one)."""
    assert os.environ.get("DISPLAY"), "no DISPLAY: pytest-xvfb did not start Xvfb"

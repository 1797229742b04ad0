"""Test set-up: a private reference cache, and the shared datasets found as the README says."""

import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))

# Always a fresh reference cache of this session's own (set, not setdefault): a developer's
# $VOLUMELIGHT_CACHE would turn the first render of a cache test into a hit on a second run.
os.environ["VOLUMELIGHT_CACHE"] = tempfile.mkdtemp(prefix="volumelight-test-cache-")
# Never the user's download cache: a dataset found there would hide a missing one.
os.environ["VOLUMELIGHT_DATA_CACHE"] = tempfile.mkdtemp(prefix="volumelight-test-data-cache-")
# Never the user's presets (a preset of theirs would shadow a shipped one).
os.environ["VOLUMELIGHT_PRESETS"] = tempfile.mkdtemp(prefix="volumelight-test-presets-")
_shared = ROOT.parent / "shared" / "datasets"
if "VOLUMELIGHT_DATA" not in os.environ and (_shared / "README.md").is_file():
    os.environ["VOLUMELIGHT_DATA"] = str(_shared)

"""volumelight reports."""

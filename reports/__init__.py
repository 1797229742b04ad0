"""volumelight reports: measures, studies, suites and publishing (see docs/ARCHITECTURE.md)."""

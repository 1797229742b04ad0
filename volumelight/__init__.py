"""The volumelight application: the command line (:mod:`volumelight.cli`) and the viewer."""

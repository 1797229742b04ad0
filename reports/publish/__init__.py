"""Publishing: HTML pages, figures and output folders."""

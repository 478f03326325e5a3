"""Composition root: the ``dronet-collect`` command, the demo and emulated flights; the only package
that imports more than one stage."""

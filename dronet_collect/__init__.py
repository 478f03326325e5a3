"""Composition root: the ``dronet-collect`` command, the demo and emulated flights.

The only package that imports more than one stage (``collector``, ``labeling``,
``firmware_stubs``); the stages meet through files whose shape ``schemas`` defines.
"""

"""File formats shared by every stage: JPEG headers, atomic writes, the fast MCAP chunk reader.

May import: ``schemas`` and external libraries; no project stage.
"""

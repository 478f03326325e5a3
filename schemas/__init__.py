"""The contracts every other package shares.

Stage: none (shared vocabulary). Topic names, metadata keys, wire constants, the JSON Schemas of
our MCAP messages (``schemas/json/*.json``), the label-override sidecar format and the project's
error base class.

May import: the standard library and numpy only; never another project package.
I/O: none, except :mod:`schemas.json_schemas`, which reads the packaged ``.json`` files.
"""

"""The contracts every package shares: topic and metadata names, wire constants, the JSON Schemas of
our MCAP messages, the label-override sidecar and the error base class.
Imports no other project package; no I/O except :mod:`schemas.json_schemas` (packaged files)."""

"""Exports to the tools labs already use, built from the canonical telemetry and the stride table.

- :mod:`jerboa_lab.exports.foxglove`: the Foxglove-native channels (official Foxglove schemas for
  the log, events, transforms and 3D scene; protobuf generated from the column contract for
  telemetry and template coordinates; JSON with a jsonschema for strides) of a recording or a
  live session.
- :mod:`jerboa_lab.exports.foxglove_live`: the same channels served live over the Foxglove
  WebSocket protocol (foxglove-sdk) and written into a live recording.
- :mod:`jerboa_lab.exports.foxglove_layout`: the Foxglove layout shipped as docs/foxglove-layout.json.

Data flows in from ingest, model and analysis; nothing upstream imports this package.
"""

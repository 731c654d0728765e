"""Writers of replay outputs: frames.csv, events.jsonl, summary.json, replay.mcap.

Determinism: for the same bag and configuration every output is byte-identical except the
clearly named timing content — the ``solve_ms`` / ``frame_ms`` columns of frames.csv (empty with
``--no-timings``) and the ``timing`` object of summary.json, which regression ignores.
"""

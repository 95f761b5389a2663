"""The floor every other uvt package may import: config-to-plain values and hashing, atomic file
writes, the content-addressed artifact cache, run-directory file names, machine description, the
progress display and the policy protocol.

Nothing in ``uvt.core`` imports any other part of uvt (tests/test_imports.py checks it)."""

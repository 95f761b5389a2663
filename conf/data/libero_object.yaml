# libero_object (docs/libero.md): as libero_spatial.yaml, another LIBERO suite.
defaults:
  - libero_spatial
  - _self_

suite: libero_object

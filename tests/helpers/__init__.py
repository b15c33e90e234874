"""Helpers the tests share: small meshes, templates and frames, one definition each."""

"""Checking renders: comparing frames with references (numpy and flip-evaluator; no renderer)."""

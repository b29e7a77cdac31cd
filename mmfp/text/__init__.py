"""Sentence-BERT text encoders with deduplication and an on-disk cache."""

from mmfp.text.encoder import DEFAULT_MODEL, TextEncoder, check_text, resolve_model_path

__all__ = ["DEFAULT_MODEL", "TextEncoder", "check_text", "resolve_model_path"]

"""Figures, one style: the analyses' figures (``analysis``) and an evolution's (``evolution``)."""

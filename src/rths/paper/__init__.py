"""Reproduction of the paper's figures and Table 4 (``rths reproduce``).

The study files of the paper ship as package data in ``studies/``.
"""

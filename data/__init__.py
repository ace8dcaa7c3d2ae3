"""Shipped case files and the paper's reference tables (package data of hmpnm)."""

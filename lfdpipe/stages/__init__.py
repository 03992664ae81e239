"""Pipeline stages: each a pure transform plus a thin shell that reads, validates, writes."""

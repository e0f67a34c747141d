# GVF predictions alone (Algorithm 2). Paper sizes; see docs/gvf.md for the choices.
defaults:
  - gvf_schema
  - _self_
name: gvf

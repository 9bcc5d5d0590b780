"""gem-bench: 2D-GEM against its baselines on TOPKIDS, SCAPE, TOSCA and FAUST (no Qt here).

- `datasets`: where the meshes and ground truth live, and the pair lists.
- `methods`: the compared methods, each computed in a worker process (`worker`).
- `runner`: pairs x methods, evaluation, maps.
- `report`: results.json, results.md and the accuracy curves.
"""

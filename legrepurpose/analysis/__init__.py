"""Analysis: one robot's rollout, sweeps and evaluation, performance maps and their analyses, design selection,
reports, benchmarks and the physics check. It may import every layer below it (`robot`, `sim`, `task`, `envs`,
`rl`); `maps`, `map_analysis` and `select` import numpy only."""

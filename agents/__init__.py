"""Analysis agents for brake-env: regression risk maps and related post-processing."""

"""The dataset browser: sequence sources, the pure browse state, the viser view, its command."""

"""The evaluation report, below `grid/`: it reads a results store (`vvlaps.store`) and never the grid's code.

- `grid_report`: `build_report`, the paper's tables and figures for `vvlaps report`;
- `aggregate`: the numbers behind them (Wilson intervals, the tables' columns, rates, search statistics);
- `plots`: the figures as PNG;
- `markup`: a report as sections, written as markdown and as HTML.
"""

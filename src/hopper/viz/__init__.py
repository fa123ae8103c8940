"""Pictures of saved data: strobes and animations of single runs, maps, learning curves.

Plotting modules use matplotlib's Agg canvas directly (no pyplot, no window), read arrays that
the compute side produced, and write files only when asked.
"""

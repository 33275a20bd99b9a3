"""What a person looks at: matplotlib figures (Agg), the Meshcat live view and self-contained
HTML replay, and the stable Graphviz export of diagrams. Imports scenario, systems and core.
"""

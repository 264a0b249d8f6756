"""The rpe-ros graph contract: every node depends on this package, not on another node's.

``rpe_graph.graph`` holds the topic and service names, the QoS profiles and the node
lifecycle (``run_node``).
"""

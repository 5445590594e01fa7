//! Matterport3D navigation graphs: loading, shortest paths (Dijkstra, networkx-compatible BFS), MatterSim angles.

"""Slow, obviously-correct chart design (method.md §3) on explicit lobe vectors.

Loops over members, Floyd–Warshall for the geodesic distances, scipy's NNLS on the vectors
themselves (not their Gram matrix): the reference for ``pocketrefl.chart.design``.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls


def distances(V):
    n = len(V)
    return np.array([[np.linalg.norm(V[i] - V[j]) for j in range(n)] for i in range(n)])


def knn_adjacency(D, k):
    n = len(D)
    adj = np.zeros((n, n), bool)
    for i in range(n):
        others = sorted((D[i, j], j) for j in range(n) if j != i)
        for _, j in others[:k]:
            adj[i, j] = adj[j, i] = True
    return adj


def components(adj):
    n = len(adj)
    label = [-1] * n
    c = 0
    for s in range(n):
        if label[s] >= 0:
            continue
        stack = [s]
        label[s] = c
        while stack:
            u = stack.pop()
            for v in range(n):
                if adj[u, v] and label[v] < 0:
                    label[v] = c
                    stack.append(v)
        c += 1
    return label


def connect(adj, D):
    """Join components by their shortest cross edge until one is left."""
    while True:
        label = components(adj)
        if max(label) == 0:
            return adj
        best = min(
            (D[i, j], i, j) for i in range(len(D)) for j in range(len(D)) if label[i] != label[j]
        )
        adj[best[1], best[2]] = adj[best[2], best[1]] = True


def floyd_warshall(adj, D):
    n = len(D)
    G = np.where(adj, D, np.inf)
    np.fill_diagonal(G, 0.0)
    for m in range(n):
        for i in range(n):
            for j in range(n):
                if G[i, m] + G[m, j] < G[i, j]:
                    G[i, j] = G[i, m] + G[m, j]
    return G


def geodesic(D, k):
    return floyd_warshall(connect(knn_adjacency(D, k), D), D)


def error(V, D, picks, m, k):
    if m in picks:
        return 0.0
    near = sorted(picks, key=lambda p: (D[m, p], picks.index(p)))[:k]
    _, r = nnls(V[near].T, V[m])
    return r / np.linalg.norm(V[m])


def select(V, *, threshold, k, graph_k, farthest):
    D = distances(V)
    G = D if graph_k is None else geodesic(D, graph_k)
    n = len(V)
    best = max((G[i, j], -i, -j) for i in range(n) for j in range(i + 1, n))
    picks = [-best[1], -best[2]]
    while len(picks) < farthest:
        free = [i for i in range(n) if i not in picks]
        picks.append(max(free, key=lambda i: (min(G[i, p] for p in picks), -i)))
    while True:
        errs = [error(V, D, picks, m, k) for m in range(n)]
        if max(errs) < threshold or max(errs) == 0:
            return picks, errs
        picks.append(int(np.argmax(errs)))

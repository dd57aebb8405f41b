"""Deprecated alias of :mod:`spt_dgpq.learner.peers` (moved in 0.2.0); import from there."""

from spt_dgpq.learner.peers import (
    DQN_HYPERPARAMS,
    PEERS_MISSING_MESSAGE,
    DQNPeer,
    DQNPolicy,
    check_peers,
    peers_available,
    resolve_dqn_hyperparams,
    train_dqn,
)

__all__ = [
    "DQN_HYPERPARAMS",
    "PEERS_MISSING_MESSAGE",
    "DQNPeer",
    "DQNPolicy",
    "check_peers",
    "peers_available",
    "resolve_dqn_hyperparams",
    "train_dqn",
]

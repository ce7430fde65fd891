"""A student's right answers, written as a student would, for the tests of the checkers."""
import inspect

import torch


def reward_to_go(rew, gamma, done):
    """The discounted reward-to-go of each step, restarted where an episode ended (homework 1)."""
    ret, running = torch.zeros_like(rew), torch.zeros_like(rew[0])
    for t in reversed(range(rew.shape[0])):
        running = rew[t] + gamma * (~done[t]).float() * running
        ret[t] = running
    return ret


#: The same answer as notebook source (a submitted notebook's cell).
REWARD_TO_GO_SOURCE = "import torch\n\n" + inspect.getsource(reward_to_go)

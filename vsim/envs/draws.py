"""Each env's episode draws (initial pose, goal pose, noise seed), taken from its own generator ahead of time,
for many envs at once.

An env draws its episodes from its generator one after the other: the initial pose (candidates until one
is in view), the goal pose, then (with pixel noise) the noise seed; the first episode after ``reset(seed=s)``
takes ``s`` as its noise seed instead of drawing one. Drawing one world's pose costs about
what drawing 64 worlds' poses in one batch does (the rejection sampler's numpy calls on tiny arrays), so
:class:`EpisodeDraws` draws the next ``depth`` episodes of every env whenever one of them has run out, in
batched rounds: round k draws, for every env short of episodes, its next episode. Each generator still
produces its numbers in the same order as one episode at a time, so an env gets the same episodes, bit
for bit, as the single env seeded alike. Before each drawn episode the generator's state is kept: an
episode whose initial or goal pose the caller fixes draws less from the generator, which is then put back
to that state and draws the rest directly (:meth:`EpisodeDraws.draw`).
"""
from __future__ import annotations

from collections import deque
from typing import NamedTuple

import numpy as np
from gymnasium.utils import seeding

from vsim.math.se3 import Pose

DEPTH = 8  # episodes drawn ahead per env


class Drawn(NamedTuple):
    """One env's episode draws, and its generator's state (and given noise seed) before them."""

    initial: Pose
    goal: Pose
    noise_seed: int
    state_before: dict
    given_noise_seed: int | None  # the reset's seed, taken as the noise seed instead of a draw


class EpisodeDraws:
    """The episode draws of ``count`` envs from their generators (``episodes.draw_poses`` draws a batch of poses).

    ``noisy``: whether an episode also draws its sensor's noise seed (``integers(2**31)``) after its poses
    (``SensingSpec.noisy``).
    """

    def __init__(self, episodes, count: int, noisy: bool, depth: int = DEPTH):
        self.episodes = episodes
        self.noisy = noisy
        self.depth = depth
        self.generators: list[np.random.Generator | None] = [None] * count
        self.ahead: list[deque[Drawn]] = [deque() for _ in range(count)]
        self.given_noise_seed: list[int | None] = [None] * count  # for the env's next episode not yet drawn

    def seeded(self, world: int) -> bool:
        return self.generators[world] is not None

    def seed(self, world: int, seed: int | None) -> None:
        """A new generator for env ``world`` (fresh entropy for None), ``seed`` its next episode's noise seed; its
        draws ahead are dropped."""
        self.generators[world], _ = seeding.np_random(seed)
        self.ahead[world].clear()
        self.given_noise_seed[world] = seed

    def take(self, worlds: list[int]) -> tuple[Pose, Pose, np.ndarray]:
        """The next episode of each of ``worlds``: (initial (n,), goal (n,), noise seeds (n,)), 0 without noise."""
        if any(not self.ahead[world] for world in worlds):
            self._draw_ahead()
        drawn = [self.ahead[world].popleft() for world in worlds]
        return (
            Pose.stack(episode.initial for episode in drawn), Pose.stack(episode.goal for episode in drawn),
            np.array([episode.noise_seed for episode in drawn], dtype=np.int64),
        )

    def draw(self, worlds: list[int], initial: Pose | None, goal: Pose | None) -> tuple[Pose, Pose, np.ndarray]:
        """The next episode of each of ``worlds`` with ``initial`` and/or ``goal`` (n,) given: each generator put back
        to its state before that episode, then only the other pose and the noise seed drawn from it."""
        for world in worlds:
            if self.ahead[world]:
                first = self.ahead[world][0]
                self.generators[world].bit_generator.state = first.state_before
                self.given_noise_seed[world] = first.given_noise_seed
                self.ahead[world].clear()
        generators = [self.generators[world] for world in worlds]
        initial = self.episodes.draw_poses("initial", generators) if initial is None else initial
        goal = self.episodes.draw_poses("goal", generators) if goal is None else goal
        return initial, goal, np.array(self._noise_seeds(worlds), dtype=np.int64)

    def _draw_ahead(self) -> None:
        """Every env's draws ahead topped up to ``depth`` episodes, one batched round per episode."""
        for _ in range(self.depth):
            short = [world for world, ahead in enumerate(self.ahead) if len(ahead) < self.depth and self.seeded(world)]
            if not short:
                return
            generators = [self.generators[world] for world in short]
            before = [(generator.bit_generator.state, self.given_noise_seed[world]) for world, generator in zip(short, generators)]
            initial = self.episodes.draw_poses("initial", generators)
            goal = self.episodes.draw_poses("goal", generators)
            for row, (world, noise_seed) in enumerate(zip(short, self._noise_seeds(short))):
                self.ahead[world].append(Drawn(initial[row], goal[row], noise_seed, *before[row]))

    def _noise_seeds(self, worlds: list[int]) -> list[int]:
        """Each env's episode noise seed (:func:`noise_seed`), its reset's seed where one is pending."""
        seeds = []
        for world in worlds:
            given, self.given_noise_seed[world] = self.given_noise_seed[world], None
            seeds.append(noise_seed(given, self.generators[world], self.noisy))
        return seeds


def noise_seed(given: int | None, generator: np.random.Generator, noisy: bool) -> int:
    """An episode's sensor noise seed: the reset's seed where one was given, else (with pixel or image noise) a draw
    from the env's generator after the episode's poses, else 0."""
    if given is not None:
        return given
    return int(generator.integers(2**31)) if noisy else 0

"""RBF networks with time delays in the hidden layer (section 2.3.2, Fig. 4).

The networks represent the control function C_s and the evaluation function r_s of an
elementary skill. Cluster ``i`` has a centre mu_i and width sigma_i,

    r_i(x) = exp(-||x - mu_i||^2 / sigma_i^2),

and with ``d`` hidden-layer delays output ``j`` adds the current memberships and their history
(the output transfer function s is the identity):

    y_j(t) = sum_i sum_{k=0..d} w_{i,j,k} r_i(x(t - k)).

Distances are taken on inputs divided component-wise by ``input_scale`` so that sensors of
different units count alike.

Optionally (``normalised``) each lag's memberships are divided by their sum before the output
layer, y_j(t) = sum_k sum_i w_{i,j,k} r_i(x(t - k)) / sum_l r_l(x(t - k)), the normalised RBF of
Moody and Darken. The paper's plain sum lets the output sag towards 0 between clusters whose
outputs differ, because the supervised clustering keeps their overlap small; with two
demonstrations of docking the robot then slows and stops half-way (measured: no start
reproduced its own demonstration). Normalised, the output between two clusters is a blend of
theirs. Whether a situation is new is always decided on the raw memberships.

Construction from demonstration data (:meth:`TimeDelayRBFNetwork.from_demonstrations`) follows
the supervised clustering idea the paper cites ([3]): a sample joins a cluster only if it is
close in the input space *and* its output is close to the cluster's output, and the overlap
allowed between two clusters depends on how similar their outputs are (similar outputs may
overlap more). A cap on the widths fixes the maximum network activity in regions not covered
by examples: farther than ``cluster_radius`` from every centre, every activation is below the
insertion threshold delta_s, so such a state counts as a new situation. The output weights are
then trained by full-batch gradient descent on the squared error.

On-line extension (section 3.1): if every activation is below delta_s, a new cluster is
inserted at x with width

    sigma = ||x - mu_k|| / sqrt(-ln delta_t),

mu_k being the nearest old centre, so that the new cluster's activation at mu_k is exactly
delta_t (the maximum overlap).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ad_arch.refinement.arrays import FloatArray, as_matrix, as_vector, open_unit_interval


class ClusteringConfig(BaseModel):
    """Parameters of network construction and of on-line cluster insertion."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    cluster_radius: float = Field(
        gt=0.0, description="input distance (scaled) within which a sample may join a cluster"
    )
    output_tolerance: float = Field(gt=0.0, description="output distance within which a sample may join a cluster")
    insertion_threshold: float = Field(
        gt=0.0, lt=1.0, description="delta_s: new situation when every activation is below it"
    )
    overlap_threshold: float = Field(
        gt=0.0, lt=1.0, description="delta_t: activation allowed at the centre of a dissimilar neighbour"
    )
    similar_overlap: float = Field(
        gt=0.0, lt=1.0, description="activation allowed at the centre of a neighbour with the same output"
    )
    hidden_delays: int = Field(ge=0, description="d: number of past membership vectors the output layer adds")
    normalised_output: bool = Field(
        default=False, description="divide each lag's memberships by their sum (normalised RBF)"
    )
    training_epochs: int = Field(ge=0, description="full-batch gradient-descent epochs for the output weights")
    training_step_fraction: float = Field(
        default=1.0,
        gt=0.0,
        lt=2.0,
        description="gradient step as a fraction of 1/lambda_max (2 is the stability limit)",
    )

    @model_validator(mode="after")
    def _overlaps_ordered(self) -> ClusteringConfig:
        if self.similar_overlap < self.overlap_threshold:
            raise ValueError(
                f"similar_overlap ({self.similar_overlap}) must be >= overlap_threshold ({self.overlap_threshold}): "
                "clusters with similar outputs may overlap more, not less"
            )
        return self


@dataclass(frozen=True, eq=False)
class Demonstration:
    """One demonstrated sequence: network inputs x(0..T) and the wanted outputs y(0..T)."""

    inputs: FloatArray
    targets: FloatArray

    def __post_init__(self) -> None:
        inputs = as_matrix(self.inputs, "Demonstration.inputs")
        targets = as_matrix(self.targets, "Demonstration.targets")
        if targets.shape[0] != inputs.shape[0]:
            raise ValueError(
                f"Demonstration.targets: has {targets.shape[0]} rows but inputs has {inputs.shape[0]}; "
                "give one target per input sample"
            )
        object.__setattr__(self, "inputs", inputs)
        object.__setattr__(self, "targets", targets)


def delay_embedding(samples: npt.ArrayLike, dead_time: int, depth: int) -> FloatArray:
    """Situations x(t) = (y(t - dead_time), ..., y(t - dead_time - depth)) from sensor samples y.

    Section 2.1 builds the state of an elementary skill from a sequence of sensor readings. Row
    ``i`` of the result is x(dead_time + depth + i); ``dead_time = 0`` includes the current sample.
    """
    readings = as_matrix(samples, "samples")
    if dead_time < 0:
        raise ValueError(f"dead_time: must be >= 0, got {dead_time}")
    if depth < 0:
        raise ValueError(f"depth: must be >= 0, got {depth}")
    first = dead_time + depth
    if readings.shape[0] <= first:
        raise ValueError(
            f"samples: {readings.shape[0]} samples are too few for dead_time={dead_time} and depth={depth}; "
            f"pass at least {first + 1}"
        )
    rows = [
        np.concatenate([readings[t - dead_time - lag] for lag in range(depth + 1)])
        for t in range(first, readings.shape[0])
    ]
    return np.stack(rows)


class TimeDelayRBFNetwork:
    """A gaussian RBF network whose output layer sums memberships over the last ``d`` steps.

    A *window* is the input history at one instant, newest first: ``window[0] = x(t)``,
    ``window[k] = x(t - k)``; it may be shorter than ``d + 1`` at the start of a skill
    application, and missing history contributes nothing.

    Args:
        centres: (n, input_dim) cluster centres, in unscaled input units.
        widths: (n,) cluster widths, in scaled input units.
        weights: (d + 1, n, output_dim); ``weights[k, i]`` is w_{i,.,k}.
        input_scale: (input_dim,) positive divisor applied to inputs before taking distances.
        insertion_threshold: delta_s.
        overlap_threshold: delta_t.
        normalised: divide each lag's memberships by their sum before the output layer.
    """

    def __init__(
        self,
        centres: npt.ArrayLike,
        widths: npt.ArrayLike,
        weights: npt.ArrayLike,
        input_scale: npt.ArrayLike,
        insertion_threshold: float,
        overlap_threshold: float,
        normalised: bool = False,
    ) -> None:
        self.normalised = bool(normalised)
        self._centres = as_matrix(centres, "centres")
        clusters, input_dim = self._centres.shape
        self._widths = as_vector(widths, "widths", clusters)
        if np.any(self._widths <= 0.0):
            raise ValueError(f"widths: every cluster width must be > 0, got {self._widths.tolist()}")
        self._weights = np.array(weights, dtype=np.float64)
        if self._weights.ndim != 3 or self._weights.shape[1] != clusters:
            raise ValueError(f"weights: expected shape (delays + 1, {clusters}, outputs), got {self._weights.shape}")
        if not np.all(np.isfinite(self._weights)):
            raise ValueError("weights: contains NaN or infinity")
        self._input_scale = as_vector(input_scale, "input_scale", input_dim)
        if np.any(self._input_scale <= 0.0):
            raise ValueError(f"input_scale: every component must be > 0, got {self._input_scale.tolist()}")
        self.insertion_threshold = open_unit_interval(insertion_threshold, "insertion_threshold")
        self.overlap_threshold = open_unit_interval(overlap_threshold, "overlap_threshold")

    # ---- construction -------------------------------------------------------------------

    @classmethod
    def from_demonstrations(
        cls,
        demonstrations: Sequence[Demonstration],
        config: ClusteringConfig,
        input_scale: npt.ArrayLike | None = None,
    ) -> TimeDelayRBFNetwork:
        """Build centres, widths and output weights from demonstrated input/output sequences.

        ``input_scale`` defaults to the per-component standard deviation of the demonstrated
        inputs; a component that never varied gets scale 1, as it adds nothing to distances
        between demonstrated samples whatever its scale.
        """
        if not demonstrations:
            raise ValueError("demonstrations: pass at least one demonstration")
        input_dim = demonstrations[0].inputs.shape[1]
        output_dim = demonstrations[0].targets.shape[1]
        for index, demo in enumerate(demonstrations):
            if demo.inputs.shape[1] != input_dim or demo.targets.shape[1] != output_dim:
                raise ValueError(
                    f"demonstrations[{index}]: has {demo.inputs.shape[1]} inputs and {demo.targets.shape[1]} outputs, "
                    f"the first has {input_dim} and {output_dim}; all demonstrations must agree"
                )
        all_inputs = np.concatenate([demo.inputs for demo in demonstrations])
        all_targets = np.concatenate([demo.targets for demo in demonstrations])
        if input_scale is None:
            spread = all_inputs.std(axis=0)
            scale = np.where(spread > 0.0, spread, 1.0)
        else:
            scale = as_vector(input_scale, "input_scale", input_dim)
            if np.any(scale <= 0.0):
                raise ValueError(f"input_scale: every component must be > 0, got {scale.tolist()}")

        centres_scaled, outputs = _supervised_clusters(all_inputs / scale, all_targets, config)
        widths = _widths_from_output_similarity(centres_scaled, outputs, config)
        weights = np.zeros((config.hidden_delays + 1, centres_scaled.shape[0], output_dim))
        weights[0] = outputs
        network = cls(
            centres_scaled * scale,
            widths,
            weights,
            scale,
            config.insertion_threshold,
            config.overlap_threshold,
            config.normalised_output,
        )
        network.fit_weights(demonstrations, config.training_epochs, config.training_step_fraction)
        return network

    # ---- shape ----------------------------------------------------------------------------

    @property
    def cluster_count(self) -> int:
        return int(self._centres.shape[0])

    @property
    def input_dimension(self) -> int:
        return int(self._centres.shape[1])

    @property
    def output_dimension(self) -> int:
        return int(self._weights.shape[2])

    @property
    def hidden_delays(self) -> int:
        return int(self._weights.shape[0] - 1)

    @property
    def centres(self) -> FloatArray:
        return self._centres.copy()

    @property
    def widths(self) -> FloatArray:
        return self._widths.copy()

    @property
    def weights(self) -> FloatArray:
        return self._weights.copy()

    @property
    def input_scale(self) -> FloatArray:
        return self._input_scale.copy()

    # ---- evaluation -----------------------------------------------------------------------

    def _input(self, state: npt.ArrayLike, field: str = "state") -> FloatArray:
        return as_vector(state, field, self.input_dimension)

    def scaled_distances(self, state: npt.ArrayLike) -> FloatArray:
        """||x - mu_i|| for every cluster, in scaled input units."""
        x = self._input(state)
        return np.asarray(np.linalg.norm((x - self._centres) / self._input_scale, axis=1), dtype=np.float64)

    def activations(self, state: npt.ArrayLike) -> FloatArray:
        """Membership r_i(x) of every cluster."""
        distances = self.scaled_distances(state)
        return np.asarray(np.exp(-((distances / self._widths) ** 2)), dtype=np.float64)

    def is_new_situation(self, state: npt.ArrayLike) -> bool:
        """True if every activation is below delta_s: the network has not seen this situation."""
        return bool(np.all(self.activations(state) < self.insertion_threshold))

    def nearest_cluster(self, state: npt.ArrayLike) -> tuple[int, float]:
        distances = self.scaled_distances(state)
        index = int(np.argmin(distances))
        return index, float(distances[index])

    def window(self, states: npt.ArrayLike, t: int) -> FloatArray:
        """The input window at instant ``t`` of a sequence of inputs (newest first)."""
        sequence = as_matrix(states, "states", self.input_dimension)
        if not 0 <= t < sequence.shape[0]:
            raise ValueError(f"t: must index the sequence of {sequence.shape[0]} states, got {t}")
        oldest = max(0, t - self.hidden_delays)
        return sequence[oldest : t + 1][::-1].copy()

    def hidden_features(self, window: npt.ArrayLike) -> FloatArray:
        """Memberships of the window, shape (d + 1, n); rows beyond the window's history are 0."""
        history = as_matrix(window, "window", self.input_dimension)
        if history.shape[0] > self.hidden_delays + 1:
            raise ValueError(
                f"window: holds {history.shape[0]} states but the network has {self.hidden_delays} delays; "
                f"pass at most {self.hidden_delays + 1}, newest first"
            )
        features = np.zeros((self.hidden_delays + 1, self.cluster_count))
        for lag, state in enumerate(history):
            memberships = self.activations(state)
            if self.normalised:
                total = float(memberships.sum())
                # Far from every centre the memberships underflow to 0: nothing to normalise.
                memberships = memberships / total if total > 0.0 else memberships
            features[lag] = memberships
        return features

    def output(self, window: npt.ArrayLike) -> FloatArray:
        """y(t) for the window ending at x(t)."""
        features = self.hidden_features(window)
        return np.asarray(np.einsum("kn,knm->m", features, self._weights), dtype=np.float64)

    def output_sequence(self, states: npt.ArrayLike) -> FloatArray:
        """y(t) for every instant of an input sequence that starts with no history."""
        sequence = as_matrix(states, "states", self.input_dimension)
        return np.stack([self.output(self.window(sequence, t)) for t in range(sequence.shape[0])])

    # ---- learning -------------------------------------------------------------------------

    def insert_cluster(self, state: npt.ArrayLike, output: npt.ArrayLike | None = None) -> int:
        """Add a cluster centred at the state; return its index.

        The width follows sigma = ||x - mu_k|| / sqrt(-ln delta_t) with mu_k the nearest centre.
        The new cluster's weights produce ``output`` (delayed weights 0), or, if no output is
        given, copy every weight of the nearest cluster (the paper's "closest old cluster").
        """
        x = self._input(state)
        nearest, distance = self.nearest_cluster(x)
        if distance == 0.0:
            raise ValueError(
                f"state: coincides with the centre of cluster {nearest}; a cluster is only inserted for a new situation"
            )
        width = distance / np.sqrt(-np.log(self.overlap_threshold))
        if output is None:
            slab = self._weights[:, nearest, :].copy()
        else:
            slab = np.zeros((self.hidden_delays + 1, self.output_dimension))
            slab[0] = as_vector(output, "output", self.output_dimension)
        self._centres = np.vstack([self._centres, x])
        self._widths = np.append(self._widths, width)
        self._weights = np.concatenate([self._weights, slab[:, None, :]], axis=1)
        return self.cluster_count - 1

    def adapt_towards(self, window: npt.ArrayLike, target: npt.ArrayLike, rate: float) -> None:
        """Move the output for this window a fraction ``rate`` of the way to ``target``.

        A normalised least-mean-squares step, Delta w = rate * (target - y) * phi / ||phi||^2,
        so ``rate`` is scale-free: 1 reaches the target exactly for this window. A window
        without any membership cannot be adapted and is left alone.
        """
        if not np.isfinite(rate):
            raise ValueError(f"rate: must be finite, got {rate}")
        wanted = as_vector(target, "target", self.output_dimension)
        features = self.hidden_features(window)
        energy = float(np.sum(features**2))
        if energy == 0.0:
            return
        error = wanted - np.einsum("kn,knm->m", features, self._weights)
        self._weights += rate * features[:, :, None] * error[None, None, :] / energy

    def fit_weights(self, demonstrations: Sequence[Demonstration], epochs: int, step_fraction: float) -> None:
        """Full-batch gradient descent on the mean squared output error over all demonstrations.

        The step is ``step_fraction / lambda_max`` of the feature covariance, which keeps the
        iteration stable whatever the number and overlap of the clusters.
        """
        if epochs < 0:
            raise ValueError(f"epochs: must be >= 0, got {epochs}")
        if not 0.0 < step_fraction < 2.0:
            raise ValueError(f"step_fraction: must lie in (0, 2) for a stable descent, got {step_fraction}")
        if epochs == 0:
            return
        rows: list[FloatArray] = []
        targets: list[FloatArray] = []
        for demo in demonstrations:
            inputs = as_matrix(demo.inputs, "demonstration inputs", self.input_dimension)
            for t in range(inputs.shape[0]):
                rows.append(self.hidden_features(self.window(inputs, t)).ravel())
            targets.append(as_matrix(demo.targets, "demonstration targets", self.output_dimension))
        features = np.stack(rows)
        wanted = np.concatenate(targets)
        covariance = features.T @ features / features.shape[0]
        largest = float(np.linalg.eigvalsh(covariance)[-1])
        if largest <= 0.0:
            return
        step = step_fraction / largest
        flat = self._weights.reshape(-1, self.output_dimension)
        for _ in range(epochs):
            flat -= step * features.T @ (features @ flat - wanted) / features.shape[0]
        self._weights = flat.reshape(self._weights.shape)


class StreamingNetwork:
    """A network fed one input at a time, keeping the history its delays need.

    This is the shape the runtime calls: :meth:`reset` when the skill is activated, then one
    call per control step. Learning on the shared network is seen at once.
    """

    def __init__(self, network: TimeDelayRBFNetwork) -> None:
        self.network = network
        self._history: deque[FloatArray] = deque(maxlen=network.hidden_delays + 1)

    def reset(self) -> None:
        self._history.clear()

    def __call__(self, state: npt.ArrayLike) -> FloatArray:
        self._history.appendleft(as_vector(state, "state", self.network.input_dimension))
        return self.network.output(np.stack(list(self._history)))


def _supervised_clusters(
    inputs_scaled: FloatArray, targets: FloatArray, config: ClusteringConfig
) -> tuple[FloatArray, FloatArray]:
    """Leader clustering in which a sample joins the nearest cluster only if outputs agree too."""
    sums_x: list[FloatArray] = []
    sums_y: list[FloatArray] = []
    counts: list[int] = []
    for x, y in zip(inputs_scaled, targets, strict=True):
        best: int | None = None
        best_distance = np.inf
        for index, count in enumerate(counts):
            centre = sums_x[index] / count
            distance = float(np.linalg.norm(x - centre))
            mean_output = sums_y[index] / count
            if (
                distance <= config.cluster_radius
                and float(np.linalg.norm(y - mean_output)) <= config.output_tolerance
                and distance < best_distance
            ):
                best, best_distance = index, distance
        if best is None:
            sums_x.append(x.copy())
            sums_y.append(y.copy())
            counts.append(1)
        else:
            sums_x[best] += x
            sums_y[best] += y
            counts[best] += 1
    count_column = np.asarray(counts, dtype=np.float64)[:, None]
    return np.stack(sums_x) / count_column, np.stack(sums_y) / count_column


def _widths_from_output_similarity(
    centres_scaled: FloatArray, outputs: FloatArray, config: ClusteringConfig
) -> FloatArray:
    """sigma_i so that cluster i's activation at its critical neighbour equals the allowed overlap.

    The allowed overlap with neighbour j runs from delta_t (very different outputs) to
    ``similar_overlap`` (equal outputs) with output similarity exp(-(||y_i - y_j|| / tol)^2).
    The width is capped so that activity beyond ``cluster_radius`` stays below delta_s.
    """
    cap = config.cluster_radius / np.sqrt(-np.log(config.insertion_threshold))
    clusters = centres_scaled.shape[0]
    widths = np.full(clusters, cap)
    if clusters == 1:
        return widths
    span = config.similar_overlap - config.overlap_threshold
    for i in range(clusters):
        distances = np.linalg.norm(centres_scaled - centres_scaled[i], axis=1)
        output_gaps = np.linalg.norm(outputs - outputs[i], axis=1)
        overlap = config.overlap_threshold + span * np.exp(-((output_gaps / config.output_tolerance) ** 2))
        # Clusters at the same input but with different outputs are contradictory samples that
        # no width can separate; they do not constrain each other.
        neighbours = distances > 0.0
        if np.any(neighbours):
            allowed = distances[neighbours] / np.sqrt(-np.log(overlap[neighbours]))
            widths[i] = min(cap, float(allowed.min()))
    return widths

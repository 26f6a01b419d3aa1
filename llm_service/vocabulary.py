"""A copy of a GGUF model whose vocabulary is cut to its frequent tokens, for sampling.

Gemma 3 270M ties its output layer to its 262,144 x 640 token embedding: 178 of the file's
247 MB, and most of every decode step once N samples are decoded together. A copy of the
model that keeps only the frequent tokens computes the same hidden states (the transformer
is untouched) and logits only for the kept rows, so sampling from it draws from the full
model's next-token distribution *conditioned on the kept set*: the kept tokens' logits are
the same numbers, their softmax is renormalised over fewer tokens. ``benchmarks/llm_speed.py``
measures what that does to the proposal distribution.

What is kept: the tokens of the texts the caller names (its prompts and the environment's
skill annotations), the model's most frequent pieces (for summaries' own words), single Latin
characters, bytes and special tokens. Prompts are still tokenized with the full vocabulary,
then mapped to the copy's ids; a token outside the kept set (a word the copy spelled from
pieces in a skill name it wrote) is spelled by the copy's own tokenizer.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# llama.cpp's token types (gguf.TokenType)
_NORMAL, _CONTROL = 1, 3
# single characters of Latin scripts stay: English text falls back to them
_LATIN_END = 0x250
# part of a copy's cache key: a change to what is kept or how it is written makes new copies
_FORMAT = 1


@dataclass(frozen=True)
class RestrictedVocabulary:
    """The copy's file and, in its token order, the original ids it kept."""

    path: Path
    kept: np.ndarray

    def __post_init__(self):
        index = np.full(int(self.kept.max()) + 1, -1, dtype=np.int64)
        index[self.kept] = np.arange(len(self.kept))
        object.__setattr__(self, "_index", index)

    @property
    def size(self) -> int:
        return len(self.kept)

    def to_restricted(self, tokens: list[int]) -> list[int] | None:
        """The copy's ids of full-vocabulary ``tokens``, or None if one was not kept."""
        index = self._index
        ids = [int(index[t]) if t < len(index) else -1 for t in tokens]
        return None if min(ids, default=0) < 0 else ids

    def to_full(self, token: int) -> int:
        return int(self.kept[token])


def kept_token_ids(tokens: list[str], token_types: np.ndarray, scores: np.ndarray,
                   n_frequent: int, required: list[int]) -> np.ndarray:
    """Sorted ids of the tokens a restricted copy keeps: ``required``, every special, byte and
    user-defined token but the unused placeholders, the ``n_frequent`` normal tokens with the
    highest scores (SentencePiece's merge ranks: the most frequent pieces), and the normal
    tokens that are a single Latin character."""
    token_types = np.asarray(token_types)
    normal = np.flatnonzero(token_types == _NORMAL)
    by_score = normal[np.argsort(-np.asarray(scores)[normal], kind="stable")]
    keep = set(by_score[:n_frequent].tolist()) | {int(t) for t in required}
    for i in normal:
        piece = tokens[i].replace("\u2581", "")
        if len(piece) == 1 and ord(piece) < _LATIN_END:
            keep.add(int(i))
    for i in np.flatnonzero(token_types != _NORMAL):
        if not (token_types[i] == _CONTROL and tokens[i].startswith("<unused")):
            keep.add(int(i))
    return np.array(sorted(keep), dtype=np.int64)


def _cuttable(reader) -> bool:
    """Whether the model ``reader`` reads can be cut: a SentencePiece vocabulary (no merges
    that removed tokens would break) ranked by scores, with the output layer tied to the token
    embedding (GPT-2-style BPE models such as SmolLM2 are not cut; their vocabularies are
    small anyway)."""
    fields = reader.fields
    arch = fields["general.architecture"].contents()
    return (fields["tokenizer.ggml.model"].contents() == "llama"
            and "tokenizer.ggml.scores" in fields
            and "tokenizer.ggml.merges" not in fields
            # fields the copy would have to rewrite and does not
            and "general.alignment" not in fields
            and f"{arch}.vocab_size" not in fields
            and not any(t.name == "output.weight" for t in reader.tensors))


def restricted_copy(source: Path, n_frequent: int, required: list[int], cache_dir: Path
                    ) -> RestrictedVocabulary | None:
    """The copy of ``source`` that keeps ``required`` tokens and ``n_frequent`` frequent ones,
    written once into ``cache_dir`` and then reused; None for a model that is not cut (that is
    remembered too). A cached answer does not read ``source``: parsing Gemma's 262k-token
    metadata takes ~13 s here."""
    import gguf

    stat = Path(source).stat()
    identity = f"{_FORMAT}:{Path(source).resolve()}:{stat.st_size}:{stat.st_mtime_ns}"
    required = sorted({int(t) for t in required})
    key = hashlib.sha256(f"{identity}:{n_frequent}:{required}".encode()).hexdigest()[:12]
    path = Path(cache_dir) / f"{Path(source).stem}-vocab-{key}.gguf"
    kept_path = path.with_suffix(".kept.npy")
    refused = Path(cache_dir) / (f"{Path(source).stem}-"
                                 f"{hashlib.sha256(identity.encode()).hexdigest()[:12]}.not-cut")
    if path.exists() and kept_path.exists():
        return RestrictedVocabulary(path, np.load(kept_path))
    if refused.exists():
        return None
    path.parent.mkdir(parents=True, exist_ok=True)
    reader = gguf.GGUFReader(str(source))
    if not _cuttable(reader):
        refused.touch()
        return None
    kept = _write_copy(reader, path, n_frequent, required)
    tmp = kept_path.with_suffix(f".tmp-{os.getpid()}.npy")
    np.save(tmp, kept)
    os.replace(tmp, kept_path)
    return RestrictedVocabulary(path, kept)


def _write_copy(reader, target: Path, n_frequent: int, required: list[int]) -> np.ndarray:
    import gguf

    fields = reader.fields
    tokens = fields["tokenizer.ggml.tokens"].contents()
    special_ids = {k for k in fields if k.startswith("tokenizer.ggml.") and k.endswith("_token_id")}
    required = [*required, *(int(fields[k].contents()) for k in special_ids)]
    kept = kept_token_ids(tokens, np.asarray(fields["tokenizer.ggml.token_type"].contents()),
                          np.asarray(fields["tokenizer.ggml.scores"].contents()), n_frequent,
                          required)
    index = {int(old): new for new, old in enumerate(kept)}
    per_token = {"tokenizer.ggml.tokens", "tokenizer.ggml.scores", "tokenizer.ggml.token_type"}
    embedding = next(t for t in reader.tensors if t.name == "token_embd.weight")

    tmp = target.with_suffix(f".tmp-{os.getpid()}")
    arch = fields["general.architecture"].contents()
    writer = gguf.GGUFWriter(str(tmp), arch=arch, endianess=reader.endianess)
    for field in fields.values():
        if field.name == "general.architecture" or field.name.startswith("GGUF."):
            continue
        value_type = field.types[0]
        sub_type = field.types[-1] if value_type == gguf.GGUFValueType.ARRAY else None
        value = field.contents()
        if field.name in per_token:
            value = [value[i] for i in kept]
        elif field.name in special_ids:
            value = index[int(value)]  # every special id is kept
        writer.add_key_value(field.name, value, value_type, sub_type=sub_type)
    tensors = [(t, t.data[kept] if t is embedding else t.data) for t in reader.tensors]
    for tensor, data in tensors:
        writer.add_tensor_info(tensor.name, data.shape, data.dtype, data.nbytes,
                               tensor.tensor_type)
    writer.write_header_to_file()
    writer.write_kv_data_to_file()
    writer.write_ti_data_to_file()
    for _, data in tensors:
        writer.write_tensor_data(np.ascontiguousarray(data), tensor_endianess=reader.endianess)
    writer.close()
    os.replace(tmp, target)
    return kept

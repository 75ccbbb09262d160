# ropeline: the user's verbs. `make demo` collects and ingests the default data set, `make train`
# trains the inverse model on it; `make test` runs every test. Cargo's build cache lives outside
# the checkout.

export CARGO_TARGET_DIR ?= $(HOME)/.cache/ropeline/target
CARGO ?= cargo
# The verbs build the release binary and run it; `BIN=path/to/ropeline` on the command line runs
# that binary instead and builds nothing (the tests of the README's commands run their own build).
BIN ?= $(CARGO_TARGET_DIR)/release/ropeline
BUILD := $(if $(filter command line,$(origin BIN)),,release)
GENERATED := data/generated

# Variables of the verbs (override on the command line: `make collect ACTIONS=500 SEED=3`).
STORE ?= $(GENERATED)/store
RAW ?= $(GENERATED)/raw
OUT ?= $(RAW)
MODEL ?= $(GENERATED)/model
# The default data set: about 100 episodes, enough for the model to beat the kNN baseline.
ACTIONS ?= 3000
SEED ?= 0
ROPE ?= red
TABLE ?= green
# ROTATE_MB: start a new log file after this many MiB of messages (`make collect`, `make demo`;
# default: [collect] rotate_mb, 1024).
ROTATE = $(if $(ROTATE_MB),--rotate-mb $(ROTATE_MB))

# FUZZ_SECONDS: how long `make fuzz` runs each target; its instrumented build has a cache of its own.
FUZZ_SECONDS ?= 60
FUZZ_TARGET_DIR ?= $(HOME)/.cache/ropeline/target-fuzz

.PHONY: fuzz fuzz-seeds build test lint fmt demo bench collect ingest index shard train eval active-experiment reproduce nightly release clean help

help:
	@echo "make demo     collect with the simulator, ingest, check the store, build the index"
	@echo "make test     run every test (what CI runs)"
	@echo "make collect  simulate the robot and record ACTIONS=$(ACTIONS) random actions to OUT=$(OUT)"
	@echo "make ingest   cut the logs under RAW=$(RAW) into episodes in STORE=$(STORE)"
	@echo "make index    build the nearest-neighbour index of STORE=$(STORE)"
	@echo "make shard    cut the latest snapshot of STORE=$(STORE) into training shards"
	@echo "make train    train the inverse model on STORE=$(STORE) into MODEL=$(MODEL)"
	@echo "make eval     the paper's evaluation of MODEL=$(MODEL) (four methods, knot, report) into OUT=$(GENERATED)/eval"
	@echo "make active-round  one active round on STORE=$(STORE) from MODEL=$(MODEL) (ROUND=k to rerun or resume one)"
	@echo "make active-experiment  EXP_N random + EXP_N active against 2*EXP_N random (EXP_N=$(EXP_N)), report in EXP/eval"
	@echo "make reproduce  the paper's experiment at 1/SCALE=$(SCALE) of its size: learning curve, active round, evaluation, report in OUT=$(GENERATED)/reproduce"
	@echo "make nightly  ingest -> index (incremental) -> shard -> train on whatever is new (cron-safe)"
	@echo "make bench    print throughput figures beside same-run baselines"
	@echo "make fuzz     fuzz every decoder of outside input for FUZZ_SECONDS each (cargo-fuzz, stable)"
	@echo "make lint     clippy (warnings are errors) and rustfmt --check"

build:
	$(CARGO) build --workspace --all-targets

release:
	$(CARGO) build --release -p ropeline

test:
	$(CARGO) test --workspace --no-fail-fast

lint:
	$(CARGO) clippy --workspace --all-targets -- -D warnings
	$(CARGO) fmt --all -- --check

fmt:
	$(CARGO) fmt --all

collect: $(BUILD)
	$(BIN) collect --spawn-sim --actions $(ACTIONS) --seed $(SEED) --rope $(ROPE) --table $(TABLE) --out $(OUT) \
	  $(if $(ROBOTS),--robots $(ROBOTS)) $(if $(FRAME_RATE),--frame-rate-hz $(FRAME_RATE)) $(ROTATE)

ingest: $(BUILD)
	$(BIN) --store $(STORE) ingest $(RAW)

index: $(BUILD)
	$(BIN) --store $(STORE) index build

shard: $(BUILD)
	$(BIN) --store $(STORE) shard

# Builds the shards if they are missing; resumes a killed run; `MINUTES=30` bounds a scheduled slot.
train: $(BUILD)
	$(if $(GRID),ROPELINE_SHARD_PICK_GRID=$(GRID)) $(BIN) --store $(STORE) train --model-dir $(MODEL) $(if $(MINUTES),--max-minutes $(MINUTES)) $(if $(OFFSETS),--bin-offsets)

# The paper's evaluation: starts the simulator's robot nodes itself, writes the report (HTML, PNG
# figures, report.json) into OUT (default data/generated/eval; `make eval OUT=<dir>`).
EVAL_OUT := $(if $(filter command line,$(origin OUT)),$(OUT),$(GENERATED)/eval)
eval: $(BUILD)
	$(BIN) --store $(STORE) eval --model-dir $(MODEL) --out $(EVAL_OUT)

# One active-collection round (docs/active-rounds.md): starts the simulator's robot node itself,
# collects toward goal images with the current model, ingests, shards and trains the next model
# into STORE/_rounds/<k>/. ROUND=k reruns (a no-op when finished) or resumes round k; ACTIONS and
# TRAIN_MODE (fine-tune, retrain) are passed on only when given on the command line.
.PHONY: active-round
active-round: $(BUILD)
	$(BIN) --store $(STORE) active-round --model-dir $(MODEL) $(if $(ROUND),--round $(ROUND)) \
		$(if $(filter command line,$(origin ACTIONS)),--actions $(ACTIONS)) $(if $(TRAIN_MODE),--train-mode $(TRAIN_MODE))

# The experiment the paper could not run: a model trained on EXP_N random + EXP_N active
# interactions against one trained on 2·EXP_N random ones (and one on EXP_N random alone), all
# imitating the same demonstrations from the same starts, in one report under EXP/eval. Each
# collection is written aside and renamed when complete, so a rerun skips what is done (delete a
# folder to redo it); ingest, train and the active round resume or do nothing on their own.
EXP ?= $(GENERATED)/experiment
EXP_N ?= 1500
define collect_once
	@[ -d $(2) ] || { rm -rf $(2).partial && $(BIN) collect --spawn-sim --actions $(1) --seed 0 --out $(2).partial --no-progress && mv $(2).partial $(2); }
endef
active-experiment: $(BUILD)
	$(call collect_once,$(EXP_N),$(EXP)/random-n/raw)
	$(BIN) --store $(EXP)/random-n/store ingest --no-progress $(EXP)/random-n/raw
	$(BIN) --store $(EXP)/random-n/store train --model-dir $(EXP)/random-n/model
	$(BIN) --store $(EXP)/random-n/store active-round --round 1 --model-dir $(EXP)/random-n/model \
		--actions $(EXP_N) --train-mode retrain --no-progress
	$(call collect_once,$$(( 2 * $(EXP_N) )),$(EXP)/random-2n/raw)
	$(BIN) --store $(EXP)/random-2n/store ingest --no-progress $(EXP)/random-2n/raw
	$(BIN) --store $(EXP)/random-2n/store train --model-dir $(EXP)/random-2n/model
	$(BIN) --store $(EXP)/random-2n/store eval --model-dir $(EXP)/random-2n/model --methods inverse_model \
		--extra-model random_n_plus_active_n=$(EXP)/random-n/store/_rounds/1/model \
		--extra-model random_n=$(EXP)/random-n/model --generalisation-repeats 0 --no-progress --out $(EXP)/eval

# The paper at its scale (docs/reproduce.md): SCALE=1 is the full 60K-interaction run (hours; run it
# again to go on where it stopped), SCALE=200 runs every stage in minutes. ROBOTS=n collects with n
# robots side by side; REMOVE_RAW=1 deletes each chunk's raw logs once ingest has taken them;
# FAMILIES=paper trains the paper's model alone (default: paper,spatial).
SCALE ?= 1
FAMILIES ?= paper,spatial
REPRODUCE_OUT := $(if $(filter command line,$(origin OUT)),$(OUT),$(GENERATED)/reproduce)
reproduce: $(BUILD)
	$(BIN) reproduce --scale $(SCALE) --families $(FAMILIES) --out $(REPRODUCE_OUT) $(if $(ROBOTS),--robots $(ROBOTS)) \
		$(if $(REMOVE_RAW),--remove-raw)

# The scheduled chain (docs/scheduled-jobs.md): `ropeline nightly` runs ingest -> index build
# --incremental -> shard -> train, each a locked job with its own log under [jobs] dir, each a
# no-op where nothing is new. Ingest's exit 3 (damaged input, everything recoverable committed)
# does not stop the chain, which then exits 3; a step that finds its job already running stops it
# with 4. It runs the release binary and does not build it (`make release` once, and after
# updates), so a scheduled run never compiles.
nightly:
	@test -x $(BIN) || { echo "nightly: $(BIN) is missing; run 'make release' first" >&2; exit 1; }
	$(BIN) --store $(STORE) nightly $(RAW) --model-dir $(MODEL) $(if $(MINUTES),--max-minutes $(MINUTES))

demo: $(BUILD)
	$(BIN) collect --spawn-sim --actions $(ACTIONS) --seed $(SEED) --rope $(ROPE) --table $(TABLE) --out $(RAW) $(ROTATE)
	$(BIN) --store $(STORE) ingest $(RAW) --report $(GENERATED)/ingest-report.json
	$(BIN) --store $(STORE) store info
	$(BIN) --store $(STORE) store check
	$(BIN) --store $(STORE) index build

# Fuzzing on stable Rust (cargo-fuzz without sanitizers): each target for FUZZ_SECONDS, starting
# from the committed corpus under fuzz/corpus/<target>/. The inputs libFuzzer finds go to
# fuzz/work/ (not committed); crashes land in fuzz/artifacts/<target>/ and are copied into the
# committed corpus, so that `make test` replays them. Exits non-zero if any target crashed.
fuzz:
	@command -v cargo-fuzz >/dev/null || $(CARGO) install cargo-fuzz --locked
	@status=0; for t in mcap_log bus_message store_manifest shard_file image; do \
	  echo "fuzz: $$t for $(FUZZ_SECONDS) s"; \
	  mkdir -p fuzz/work/$$t; \
	  (cd fuzz && $(CARGO) fuzz run --sanitizer none --target-dir $(FUZZ_TARGET_DIR) $$t work/$$t corpus/$$t -- -max_total_time=$(FUZZ_SECONDS) -rss_limit_mb=2048) || status=1; \
	  for f in fuzz/artifacts/$$t/crash-* fuzz/artifacts/$$t/oom-* fuzz/artifacts/$$t/timeout-*; do \
	    [ -e "$$f" ] && cp "$$f" fuzz/corpus/$$t/ && echo "fuzz: kept $$f in fuzz/corpus/$$t"; \
	  done; \
	done; exit $$status

# Writes the seed inputs of every fuzz target into fuzz/corpus/.
fuzz-seeds:
	$(CARGO) test -p ropeline-fuzz-targets --test corpus -- --ignored write_seeds

bench:
	$(CARGO) bench -p ropeline --bench store
	$(CARGO) bench -p ropeline --bench collect
	$(CARGO) bench -p ropeline-sim
	$(CARGO) bench -p ropeline-robot
	$(CARGO) bench -p ropeline-ingest
	$(CARGO) bench -p ropeline-index
	$(CARGO) bench -p ropeline-vision
	$(CARGO) bench -p ropeline-train
	$(CARGO) bench -p ropeline-eval

clean:
	rm -rf $(GENERATED)

# The two commands of the README. Each installs what it needs first.

DEMO_OUT ?= out/demo-t07
# The ONNX Runtime library deploy/install-deps.sh fetches (the inference tests load it).
export DECKWATCH_ORT_LIB ?= $(CURDIR)/.deps/onnxruntime/libonnxruntime.so.1.31.1

.PHONY: demo test deps

deps:
	@bash deploy/install-deps.sh

# The main job: Table 5.1 scenario t07 (80 km/h eastward) rendered on
# cameras 4 and 6, replayed into two camera nodes, merged by the aggregator
# over Zenoh on loopback, scored against the ground truth.
demo: deps
	bash deploy/demo.sh $(DEMO_OUT)

# Every test, plus the formatting and lint gates.
test: deps
	cargo fmt --all -- --check
	cargo clippy --workspace --all-targets --locked -- -D warnings
	cargo test --workspace --locked

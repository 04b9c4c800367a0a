#!/usr/bin/env bash
# The project speaks of itself only: no work sessions, dates of work, issue
# numbers or commit hashes in the README, the docs, results files or code
# comments (git history keeps how the work went). Prints every hit and fails
# if there is one. onnxruntime's InferenceSession is not a work session.
set -euo pipefail
cd "$(dirname "$0")/.."
words='\bsessions?\b|\bissues? #?[0-9]+|\bcommits? [0-9a-f]{7,}|\b20[0-9]{2}-[01][0-9]-[0-3][0-9]\b'
hits=$(
    {
        git grep -nIiE "$words" -- README.md docs results models/README.md || true
        git grep -nIiE "(//|#).*($words)" -- '*.rs' '*.py' '*.sh' '*.toml' ':!scripts/check_words.sh' || true
    } | grep -v InferenceSession || true
)
if [[ -n "$hits" ]]; then
    echo "work-process words in the project's own text:" >&2
    echo "$hits" >&2
    exit 1
fi

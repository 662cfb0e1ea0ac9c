#!/bin/bash
# A/B of the RL actor's socket order: first cycles of short dw runs. A = sockets after the Q-table (main), B = before.
cd /work/wt/integ7
export DEEPNNCAR_CACHE=/tmp/dnc-cache-integ7
cp actors/rl.py /tmp/rlfirst/rl-B.py
git show HEAD:actors/rl.py > /tmp/rlfirst/rl-A.py
for i in 1 2 3 4 5 6; do
  for v in A B; do
    cp /tmp/rlfirst/rl-$v.py actors/rl.py
    .venv/bin/deepnncar up --hal sim --strategy dw --speed 0.35 --cycles 150 --quiet --report /tmp/rlfirst/$v-$i.json > /tmp/rlfirst/$v-$i.log 2>&1
  done
done
cp /tmp/rlfirst/rl-B.py actors/rl.py
echo done > /tmp/rlfirst/done

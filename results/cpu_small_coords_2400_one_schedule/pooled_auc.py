import json, sys
def auc(errs, tmax=0.1, n=1000):
    errs=[e if e is not None else float('inf') for e in errs]
    if not errs: return float('nan')
    s=0.0
    for k in range(n):
        t=(k+0.5)*tmax/n
        s+=sum(1 for e in errs if e<t)/len(errs)
    return 100*s/n
# Instance-pooled ADD(-S) AUC (area under the accuracy curve to 10 cm) of eval results.json files.
# Usage: python3 pooled_auc.py runs/mf2400/eval-val2-none/results.json ...
for path in sys.argv[1:]:
    r=json.load(open(path))
    def err(x): return x['errors']['add_or_add_s']
    low=[err(x) for x in r if x['visibility']<0.3]
    print(path, 'pooled all %.1f' % auc([err(x) for x in r]), 'pooled <0.3 %.1f (%d)' % (auc(low), len(low)))

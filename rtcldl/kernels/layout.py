"""Index constants of the flat state/layout arrays the kernels work on.

Every object keeps its numbers in one C-contiguous float64 ``state`` array
and describes where things are in one int64 ``layout`` array, so a kernel
call from Python unboxes two arrays instead of dozens.  Inner loops never do
offset arithmetic: a kernel turns offsets into 1-D/2-D views once per layer.

Filter bank layout (``BANK_*``)::

    [kind, n_channels, n_filters, off_coef, off_state, off_out, size]

Network layout: a header (``NET_*``) followed by one record of ``LAYER_REC``
ints per layer (``LAY_*``).  Network state holds a small scalar header
(``NS_*``) and, per layer, the parameters ``[eta, eta_bias, gain, wbound, step]``.

Learner layout: a header (``LRN_*``) whose entries locate the bank's and the
network's own state/layout inside the learner's combined arrays.
"""

# --- filter bank -----------------------------------------------------------
BANK_KIND = 0
BANK_NCH = 1
BANK_NF = 2
BANK_OFF_COEF = 3
BANK_OFF_STATE = 4
BANK_OFF_OUT = 5
BANK_SIZE = 6
BANK_LAYOUT_LEN = 7

KIND_IIR = 0
KIND_DELAY = 1

# --- network ---------------------------------------------------------------
NET_NLAYERS = 0
NET_NIN = 1
NET_PROP = 2
NET_OFF_INPUT = 3
NET_OFF_ERR = 4
NET_NOUT = 5
NET_SIZE = 6
NET_HDR = 8

LAY_N = 0          # neurons in this layer
LAY_M = 1          # inputs to this layer
LAY_ACT = 2        # activation code
LAY_BIAS = 3       # 1 if the layer has a bias
LAY_OFF_W = 4
LAY_OFF_B = 5
LAY_OFF_S = 6      # pre-activations s^l of the last forward pass
LAY_OFF_Y = 7      # activations Lambda^l of the last forward pass
LAY_OFF_D = 8      # deltas of the last learn
LAY_OFF_PAR = 9    # [eta, eta_bias, gain, wbound, step]
LAYER_REC = 10

PAR_ETA = 0
PAR_ETA_B = 1
PAR_GAIN = 2
PAR_WBOUND = 3     # an upper bound of max|W| kept so divergence checks stay O(n)
PAR_STEP = 4       # bound of this update's largest change, from the divergence check
PAR_LEN = 5

NS_UPDATES = 0     # number of weight updates applied
NS_HAS_FORWARD = 1 # 1.0 once a forward pass has filled s and y
NS_LEN = 4

PROP_BACKPROP = 0
PROP_LOCAL = 1

ACT_TANH = 0
ACT_SIGMOID_CENTERED = 1
ACT_LINEAR = 2
ACT_RELU = 3

# --- learner ---------------------------------------------------------------
LRN_OFF_BANK = 0
LRN_LEN_BANK = 1
LRN_LOFF_BANK = 2
LRN_LLEN_BANK = 3
LRN_OFF_NET = 4
LRN_LEN_NET = 5
LRN_LOFF_NET = 6
LRN_LLEN_NET = 7
LRN_OFF_C = 8          # output weights c
LRN_NOUT = 9
LRN_NSEC = 10          # error-filter sections (0: no filter, e = E)
LRN_OFF_EFCOEF = 11    # (nsec, 6) SOS
LRN_OFF_EFSTATE = 12   # (nout, nsec, 2) DF-II-transposed state per error channel
LRN_LAG = 13
LRN_OFF_FLAGS = 14
LRN_HDR = 16

FLAG_LEARNING = 0      # 1.0 learn, 0.0 frozen
FLAG_STATUS = 1        # status code of the last tick
FLAG_TICKS = 2         # ticks completed
FLAG_ESCRATCH = 3      # one-slot buffer for a scalar error
FLAG_LEN = 4

# --- status codes returned by kernels ------------------------------------------
OK = 0
ERR_X_SHAPE = 1
ERR_X_NONFINITE = 2
ERR_E_NONFINITE = 3
ERR_E_SHAPE = 4
ERR_OUTPUT_NONFINITE = 5
ERR_NO_FORWARD = 6
ERR_DIVERGED = 100     # + layer index

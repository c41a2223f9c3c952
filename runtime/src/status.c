/* Status codes as text. */
#include "nm/nm.h"

const char *nm_status_str(nm_status status)
{
    switch (status) {
    case NM_OK: return "NM_OK";
    case NM_ERR_USAGE: return "NM_ERR_USAGE";
    case NM_ERR_NAME: return "NM_ERR_NAME";
    case NM_ERR_BOUNDS: return "NM_ERR_BOUNDS";
    case NM_ERR_UNIT: return "NM_ERR_UNIT";
    case NM_ERR_SOLVER: return "NM_ERR_SOLVER";
    case NM_ERR_IO: return "NM_ERR_IO";
    case NM_ERR_MEMORY: return "NM_ERR_MEMORY";
    }
    return "NM_ERR_UNKNOWN";
}
